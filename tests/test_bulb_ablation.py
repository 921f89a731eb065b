"""Tests of the bulb without self-centring (``BulbGeometry(bottom="flat")``, the ablation of the bayonet
experiment): its shapes, PyBullet's rounding of its rim, where a press along the axis takes it compared with the
rounded bulb, and its capture ranges and searched coordinates."""

import numpy as np
import pybullet as p
import pytest

from pitrepro import quaternion as Q
from pitrepro.experiments import bulb_search
from pitrepro.sim.bulb import BOTTOMS, BulbGeometry, bulb, bulb_for, bulb_shapes
from pitrepro.sim.casing import CasingGeometry, PlatePose, add_casing, pose_matrix
from pitrepro.sim.world import World, WorldConfig

from helpers import press_bulb  # noqa: E402

pytestmark = pytest.mark.slow  # closed-loop presses on the casing


def test_the_flat_bulb_is_a_cylinder_with_its_face_at_the_tip_and_the_rounded_one_is_unchanged():
    rounded, flat = BulbGeometry(), BulbGeometry(bottom="flat")
    assert rounded.bottom == "rounded" and BOTTOMS == ("rounded", "flat")
    assert flat.tip == rounded.tip  # the pins sit as far behind the flat face as behind the rounded apex
    kind, (radius, length), position, quaternion = bulb_shapes(flat)[0]
    assert kind == "cylinder" and radius == flat.base_radius
    assert np.allclose(Q.rotate(np.asarray(quaternion), [0.0, 0.0, 1.0]), [1.0, 0.0, 0.0])  # along the bulb axis
    assert position[0] + length / 2 == pytest.approx(flat.tip)  # the flat face
    assert position[0] - length / 2 == pytest.approx(-(flat.back + flat.base_radius))  # the capsule's extent
    # the pins and the glass are the same shapes; the rounded bulb is the capsule it was
    assert bulb_shapes(flat)[1:] == bulb_shapes(rounded)[1:]
    kind, (radius, cylinder), position, _ = bulb_shapes(rounded)[0]
    assert kind == "capsule" and position[0] + cylinder / 2 + radius == pytest.approx(rounded.tip)
    assert bulb_shapes(BulbGeometry(bottom="rounded")) == bulb_shapes(BulbGeometry())
    made = bulb_for(CasingGeometry(), bottom="flat")
    assert made.bottom == "flat" and made.base_radius == CasingGeometry().base_radius
    tool = bulb(flat)
    assert tool.meta["tip"] == flat.tip and tool.inertia == bulb(rounded).inertia
    # the locked flat bulb's face stays clear of the bore's bottom, as the rounded one's apex
    casing = CasingGeometry()
    assert casing.mouth_depth + casing.groove_width - flat.pin_diameter / 2 + flat.tip < casing.bore_depth


@pytest.mark.parametrize("bottom", ["square", "", None, 1])
def test_a_bad_bottom_is_refused(bottom):
    with pytest.raises(ValueError, match="BulbGeometry.bottom"):
        BulbGeometry(bottom=bottom)


def test_pybullet_rounds_the_flat_rim_and_the_mouths_edge_by_the_collision_margin():
    """A small sphere a distance ``D`` from a flat face reads ``D - a``; on the diagonal off a sharp edge too,
    but off an edge rounded by ``m`` it reads ``D - a + m (sqrt 2 - 1)``: the flat bulb's rim and the mouth's
    inner edge are both rounded by :data:`~pitrepro.experiments.bulb_search.COLLISION_MARGIN` (the margin of
    the flat bottom's capture range)."""
    g = bulb_for(CasingGeometry(), bottom="flat")
    casing_g = CasingGeometry()
    world = World(WorldConfig(tool=bulb(g)))
    a, D = 5e-4, 2e-3
    try:
        c = world.client
        probe = p.createMultiBody(0, p.createCollisionShape(p.GEOM_SPHERE, radius=a, physicsClientId=c),
                                  basePosition=[0.0, 0.0, 2.0], physicsClientId=c)
        position, quaternion = world.tool_pose()
        B = pose_matrix(position, quaternion)
        casing = add_casing(c, PlatePose())
        C = casing.frame()

        def distance(T, local, bodies, link=-1):
            p.resetBasePositionAndOrientation(probe, (T[:3, :3] @ local + T[:3, 3]).tolist(), [0, 0, 0, 1],
                                              physicsClientId=c)
            return min(pt[8] for body in bodies
                       for pt in p.getClosestPoints(body, probe, 0.01, linkIndexA=link, physicsClientId=c))

        s = D / np.sqrt(2.0)
        tool = dict(bodies=[world.robot_id], link=world.tool_link)
        face = distance(B, np.array([g.tip + D, 0.0, 0.0]), **tool)
        rim = distance(B, np.array([g.tip + s, 0.0, g.base_radius + s]), **tool)
        top = distance(C, np.array([-D, 0.0, casing_g.bore_radius + 0.5 * casing_g.wall]), casing.housing.ids)
        edge = distance(C, np.array([-s, 0.0, casing_g.bore_radius - s]), casing.housing.ids)
    finally:
        world.close()
    m = bulb_search.COLLISION_MARGIN
    assert face == pytest.approx(D - a, abs=1e-6) and top == pytest.approx(D - a, abs=1e-6)
    for diagonal in (rim, edge):
        assert (diagonal - (D - a)) / (np.sqrt(2.0) - 1.0) == pytest.approx(m, rel=0.05)


def test_the_rounded_bottom_centres_an_offset_bulb_the_flat_one_stays_on_the_mouth():
    """3 mm off the axis (beyond the flat bottom's capture range, well inside the rounded one's) the rounded
    bulb slides into the bore and its pins drop past the mouth; the flat one rests with its face on the mouth's
    top (the pins' axis ``tip`` short of the mouth, within a quarter of the experiment's drop threshold), off the
    axis by about the offset. On the axis, and within its capture range, the flat one drops in too."""
    from pitrepro.experiments.bulb import BulbScenario

    casing = CasingGeometry()
    rounded, flat = bulb_for(casing), bulb_for(casing, bottom="flat")
    capture = bulb_search.capture_ranges(casing, flat)["lateral_mm"]
    offset = 3.0
    assert capture + 0.5 < offset < bulb_search.capture_ranges(casing, rounded)["lateral_mm"] - 0.5
    centred = press_bulb(rounded, lateral_mm=offset)
    assert centred[-1].depth > casing.mouth_depth and centred[-1].lateral < casing.radial_clearance + 1e-4
    stuck = press_bulb(flat, lateral_mm=offset)
    assert all(abs(s.depth + flat.tip) < 0.25 * BulbScenario().drop_threshold for s in stuck[3:])
    assert not any(s.inserted for s in stuck) and stuck[-1].lateral > 1e-3 * (offset - 1.0)
    for lateral_mm in (0.0, 0.5 * capture):
        entered = press_bulb(flat, lateral_mm=lateral_mm)
        assert entered[-1].depth > casing.mouth_depth, lateral_mm
        assert entered[-1].lateral < casing.radial_clearance + 1e-4


def test_the_flat_bottoms_capture_range_is_the_clearance_and_the_edges_rounding(monkeypatch):
    """Without the lead-in the lateral capture is the radial clearance plus what the two edges' rounding adds
    (below twice the margin, less with more friction), a fraction of the rounded bottom's; with sharp edges it
    is the clearance alone, under half a millimetre. The angular window of the pins does not depend on the
    bottom."""
    casing = CasingGeometry()
    rounded = bulb_search.capture_ranges(casing, bulb_for(casing))
    flat = bulb_search.capture_ranges(casing, bulb_for(casing, bottom="flat"))
    clearance_mm, margin_mm = 1e3 * casing.radial_clearance, 1e3 * bulb_search.COLLISION_MARGIN
    assert clearance_mm < flat["lateral_mm"] < clearance_mm + 2 * margin_mm
    assert flat["lateral_mm"] < rounded["lateral_mm"] / 3
    assert bulb_search.capture_ranges(casing, bulb_for(casing, bottom="flat"), friction=0.5)["lateral_mm"] < \
        flat["lateral_mm"]
    assert flat["angle_deg"] == rounded["angle_deg"]
    monkeypatch.setattr(bulb_search, "COLLISION_MARGIN", 0.0)
    sharp = bulb_search.capture_ranges(casing, bulb_for(casing, bottom="flat"))
    assert sharp["lateral_mm"] == pytest.approx(clearance_mm) and sharp["lateral_mm"] < 0.5
    assert bulb_search.capture_ranges(casing, bulb_for(casing)) == rounded  # the rounded bottom has no margin term


def test_the_flat_bulb_keeps_the_lateral_coordinates_where_the_rounded_bottom_would_take_them():
    """The taught prior as the trial maps it (:meth:`SearchSpace.from_prior` with the scenario's grasp spread and
    lateral unit; a rigid motion of the casing moves its reference with it, so the located prior's spread in the
    search coordinates is the same): the flat bottom captures a smaller share of it laterally than the rounded
    one, short of :data:`~pitrepro.experiments.bulb_search.COVERAGE`, so its lateral pair is searched. With the
    prior's lateral spread halved, the rounded bottom takes the lateral uncertainty (the angle alone is searched)
    and the flat one still does not."""
    from pitrepro.experiments.bulb import BulbScenario, teaching
    from pitrepro.search.gmm import GaussianMixture

    scenario = BulbScenario()
    taught, _ = teaching()
    unit = 1e-3 * scenario.search_lateral_unit_mm
    space = bulb_search.SearchSpace.from_prior(taught.prior, scenario.grasp_std_deg, unit)
    T = np.eye(4)
    T[:3, :3] = Q.matrix_from_quaternion(Q.from_rotation_vector([0.3, -0.2, 0.5]))
    T[:3, 3] = [0.02, -0.03, 0.01]
    moved = bulb_search.SearchSpace.from_prior(taught.prior.moved(T), scenario.grasp_std_deg, unit)
    assert np.allclose(moved.mixture.covariances, space.mixture.covariances, atol=1e-9)
    casing = CasingGeometry()
    rounded = bulb_search.capture_ranges(casing, bulb_for(casing))
    flat = bulb_search.capture_ranges(casing, bulb_for(casing, bottom="flat"))
    share = bulb_search.captured(space, flat)["lateral"]
    assert share < bulb_search.captured(space, rounded)["lateral"] and share < bulb_search.COVERAGE
    assert bulb_search.choose_dims(space, flat) == bulb_search.SEARCH_DIMS
    m = space.mixture
    S = np.diag([0.5, 0.5, 1.0])
    narrow = bulb_search.SearchSpace(GaussianMixture(m.weights, m.means @ S, np.einsum("ij,kjl,lm->kim", S,
                                                                                          m.covariances, S)),
                                     space.reference_position, space.reference_quaternion, unit)
    assert bulb_search.choose_dims(narrow, rounded) == ("angle_deg",)
    assert bulb_search.choose_dims(narrow, flat) == bulb_search.SEARCH_DIMS
