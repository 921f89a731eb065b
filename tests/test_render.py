"""Offscreen pictures of a PyBullet world: not blank, the rod and the ring in view, framing fits the points."""

import numpy as np
import pybullet as p
import pytest

from pitrepro.sim import scene
from pitrepro.sim.render import aabb_points, camera_axes, camera_image, framing, render
from pitrepro.sim.world import World, WorldConfig


@pytest.fixture(scope="module")
def world():
    w = World(WorldConfig(tool="ring"))
    rod = w.add_rod(scene.demo_wire(), radius=0.005)
    w.reset_tcp(*rod.current_wire().frame(0.0), actual=True)
    yield w
    w.close()


@pytest.mark.parametrize("yaw, pitch", [(135.0, -25.0), (-160.0, -25.0)])
def test_picture_shows_rod_ring_and_arm(world, yaw, pitch):
    image = render(world, yaw=yaw, pitch=pitch, width=320, height=240)
    assert image.rgb.shape == (240, 320, 3) and image.rgb.dtype == np.uint8
    # not blank: a background and shaded surfaces of many colours
    assert image.rgb.std() > 10.0 and len(np.unique(image.rgb.reshape(-1, 3), axis=0)) > 100
    rod = world.environment[0]
    assert image.pixels_of(rod.ids) > 0.005 * image.body.size  # the rod is in view, not a speck
    assert image.pixels_of(world.robot_id) > 0.01 * image.body.size  # the arm (with the ring) too
    assert image.pixels_of(-1) > 0.1 * image.body.size  # and it is framed with some room
    # the rod's pixels are drawn in the rod's grey, not the background's colour
    # the rod's midpoint, projected with the picture's own matrices, lands on a rod pixel (or right next to one)
    middle = rod.current_wire().frame(0.5 * rod.current_wire().length)[0]
    column, row = np.round(image.pixel(middle)).astype(int)
    window = image.body[max(row - 2, 0):row + 3, max(column - 2, 0):column + 3]
    assert np.isin(window, rod.ids).any()
    background = np.median(image.rgb[image.body == -1], axis=0)
    rod_colour = np.median(image.rgb[np.isin(image.body, rod.ids)], axis=0)
    assert np.abs(rod_colour - background).max() > 30


def test_looking_away_leaves_the_rod_out(world):
    rod = world.environment[0]
    position, _ = rod.pose()
    away = position + np.array([0.0, 0.0, -3.0])  # a target far below the rod, seen from a short distance
    image = camera_image(world.client, away, 0.3, yaw=0.0, pitch=-80.0, width=64, height=48)
    assert image.pixels_of(rod.ids) == 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_framing_fits_every_point_in_the_view(seed):
    """Project with PyBullet's own view and projection matrices: the points fill the view at margin 1."""
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(30, 3)) * rng.uniform(0.05, 0.5, size=3) + rng.normal(size=3)
    yaw, pitch, fov, aspect = rng.uniform(-180, 180), rng.uniform(-60, -5), 40.0, 4.0 / 3.0
    target, distance = framing(points, yaw, pitch, fov, aspect, margin=1.0)
    view = np.asarray(p.computeViewMatrixFromYawPitchRoll(target.tolist(), distance, yaw, pitch, 0.0, 2))
    projection = np.asarray(p.computeProjectionMatrixFOV(fov, aspect, 0.01, 100.0))
    clip = np.c_[points, np.ones(len(points))] @ (projection.reshape(4, 4).T @ view.reshape(4, 4).T).T
    ndc = clip[:, :2] / clip[:, 3:]
    assert np.all(np.abs(ndc) <= 1.0 + 1e-6)
    assert np.isclose(np.abs(ndc).max(), 1.0, atol=1e-6)  # tight at margin 1
    assert np.allclose(ndc.max(axis=0) + ndc.min(axis=0), 0.0, atol=0.02)  # centred
    right, up, back = camera_axes(yaw, pitch)
    axes = np.array([right, up, back])
    assert np.allclose(axes @ axes.T, np.eye(3), atol=1e-6)  # orthonormal (PyBullet's matrices are float32)


def test_bad_input(world):
    with pytest.raises(ValueError, match="points"):
        framing(np.zeros((0, 3)))
    with pytest.raises(ValueError, match="points"):
        framing(np.array([[0.0, np.nan, 0.0]]))
    with pytest.raises(ValueError, match="fov"):
        framing(np.zeros((2, 3)), fov=0.0)
    with pytest.raises(ValueError, match="distance"):
        camera_image(world.client, (0.0, 0.0, 0.0), 0.0)
    with pytest.raises(ValueError, match="target"):
        camera_image(world.client, (0.0, np.inf, 0.0), 1.0)
    with pytest.raises(ValueError, match="pixels"):
        camera_image(world.client, (0.0, 0.0, 0.0), 1.0, width=4)
    with pytest.raises(ValueError, match="robot link"):
        render(world, robot_links=(42,))
    with pytest.raises(ValueError, match="no bodies"):
        aabb_points(world.client, [])
