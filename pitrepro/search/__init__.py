"""Initial-pose search with ergodic control (Sec. IV): Gaussian mixtures, the ergodic controller of
Mathew & Mezic 2011 ([23]) with a tensor-train path after Shetty, Silverio & Calinon 2022 ([24]), the GMM sampling
and spiral baselines, and the time-to-find evaluation behind the paper's Fig. 4 claim.

All searchers share one start rule (:mod:`pitrepro.search.ergodic`): a start on a face of the box or outside it
is never moved; the searcher first travels straight to the nearest interior point at its speed limit, and that
time counts in the time to find.
"""

from pitrepro.search.baselines import sampling_trajectory, spiral_pitch, spiral_trajectory, spiral_vertices
from pitrepro.search.basis import (
    basis_1d,
    ergodic_metric,
    ergodic_metric_curve,
    gmm_coefficients,
    sign_reflections,
    trajectory_coefficients,
    weights_lambda,
)
from pitrepro.search.ergodic import (
    WALL_MARGIN,
    ErgodicController,
    TTOptions,
    entry_point,
    entry_velocity,
    fold_into,
    interior_bounds,
)
from pitrepro.search.evaluate import (
    METHODS,
    SearchResult,
    SearchSetting,
    evaluate,
    fig4_distribution,
    fig4_setting,
    first_hit_times,
)
from pitrepro.search.gmm import GaussianMixture, default_bounds

__all__ = [
    "GaussianMixture", "default_bounds", "basis_1d", "gmm_coefficients", "sign_reflections", "weights_lambda",
    "trajectory_coefficients", "ergodic_metric", "ergodic_metric_curve", "ErgodicController", "TTOptions",
    "WALL_MARGIN", "interior_bounds", "entry_point", "entry_velocity", "fold_into",
    "sampling_trajectory", "spiral_trajectory", "spiral_vertices", "spiral_pitch", "evaluate", "SearchResult",
    "SearchSetting", "fig4_distribution", "fig4_setting", "first_hit_times", "METHODS",
]
