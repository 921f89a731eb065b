"""Tests of the Meshcat mirror (pitrepro.viz) on PyBullet primitive, mesh and compound bodies and on the FR3."""

import base64
import html
import os
import re

import numpy as np
import pybullet as p
import pybullet_data
import pytest
import umsgpack

from pitrepro.viz import Scene


@pytest.fixture
def client():
    c = p.connect(p.DIRECT)
    yield c
    p.disconnect(c)


def pose(position, quaternion_xyzw):
    x, y, z, w = quaternion_xyzw
    T = np.eye(4)
    T[:3, :3] = np.array(p.getMatrixFromQuaternion([x, y, z, w])).reshape(3, 3)
    T[:3, 3] = position
    return T


def decoded_commands(page: str) -> list[dict]:
    blobs = re.search(r"const commands = \[(.*?)\];", page, re.S).group(1)
    return [umsgpack.unpackb(base64.b64decode(b.strip().strip('"'))) for b in blobs.split(",") if b.strip()]


def test_primitives_and_base_inertial_offset(client):
    orn = p.getQuaternionFromEuler([0.3, -0.2, 0.9])
    box_v = p.createVisualShape(p.GEOM_BOX, halfExtents=[0.1, 0.2, 0.3], visualFramePosition=[0.5, 0, 0],
                                rgbaColor=[1, 0, 0, 0.5], physicsClientId=client)
    box_c = p.createCollisionShape(p.GEOM_BOX, halfExtents=[0.1, 0.2, 0.3], physicsClientId=client)
    # the base's centre of mass is offset from its link frame: the visual frame is relative to the link frame
    box = p.createMultiBody(1.0, box_c, box_v, basePosition=[1, 2, 3], baseOrientation=orn,
                            baseInertialFramePosition=[0, 0.3, 0], physicsClientId=client)
    sphere = p.createMultiBody(0, -1, p.createVisualShape(p.GEOM_SPHERE, radius=0.07, physicsClientId=client),
                               basePosition=[0, 0, 1], physicsClientId=client)
    capsule = p.createMultiBody(0, -1, p.createVisualShape(p.GEOM_CAPSULE, radius=0.05, length=0.3,
                                                           physicsClientId=client), physicsClientId=client)
    cylinder = p.createMultiBody(0, -1, p.createVisualShape(p.GEOM_CYLINDER, radius=0.05, length=0.3,
                                                            physicsClientId=client), physicsClientId=client)
    mesh_file = os.path.join(pybullet_data.getDataPath(), "cube.obj")
    mesh = p.createMultiBody(0, -1, p.createVisualShape(p.GEOM_MESH, fileName=mesh_file, meshScale=[0.1, 0.2, 0.3],
                                                        physicsClientId=client),
                             basePosition=[0, 1, 0], physicsClientId=client)
    scene = Scene(start_server=False)
    scene.mirror(client=client)
    assert scene.skipped == []
    poses = scene.poses()
    expected_box = pose([1, 2, 3], orn) @ pose([0.5, 0, 0], [0, 0, 0, 1])
    np.testing.assert_allclose(poses[f"/meshcat/pitrepro/body{box}/link-1/link0"], expected_box, atol=1e-9)
    np.testing.assert_allclose(poses[f"/meshcat/pitrepro/body{sphere}/link-1/link0"][:3, 3], [0, 0, 1], atol=1e-12)
    objects = {c["path"]: c for c in decoded_commands(scene.static_html()) if c["type"] == "set_object"}
    geometry = lambda path: objects[path]["object"]["geometries"][0]  # noqa: E731
    box_geom = geometry(f"/meshcat/pitrepro/body{box}/link-1/link0/geom")
    assert (box_geom["type"], box_geom["width"], box_geom["height"], box_geom["depth"]) == ("BoxGeometry", 0.2,
                                                                                              0.4, 0.6)
    assert objects[f"/meshcat/pitrepro/body{box}/link-1/link0/geom"]["object"]["materials"][0]["opacity"] == 0.5
    assert geometry(f"/meshcat/pitrepro/body{sphere}/link-1/link0/geom")["type"] == "SphereGeometry"
    for part in ("cylinder", "cap_top", "cap_bottom"):
        assert f"/meshcat/pitrepro/body{capsule}/link-1/link0/{part}" in objects
    assert f"/meshcat/pitrepro/body{cylinder}/link-1/link0/cylinder" in objects
    assert geometry(f"/meshcat/pitrepro/body{mesh}/link-1/link0/geom")["format"] == "obj"
    transforms = {c["path"]: np.array(c["matrix"]).reshape(4, 4).T for c in decoded_commands(scene.static_html())
                  if c["type"] == "set_transform"}
    np.testing.assert_allclose(np.diag(transforms[f"/meshcat/pitrepro/body{mesh}/link-1/link0/geom"]),
                               [0.1, 0.2, 0.3, 1])
    cap_top = transforms[f"/meshcat/pitrepro/body{capsule}/link-1/link0/cap_top"]
    assert cap_top[2, 3] == pytest.approx(0.15)


def test_compound_multilink_body_follows_its_links(client):
    shape = p.createCollisionShape(p.GEOM_CAPSULE, radius=0.005, height=0.1, physicsClientId=client)
    n = 3
    body = p.createMultiBody(
        0, shape, -1, basePosition=[0.2, 0, 0.5], linkMasses=[0] * n, linkCollisionShapeIndices=[shape] * n,
        linkVisualShapeIndices=[-1] * n, linkPositions=[[0, 0, 0.1]] * n, linkOrientations=[[0, 0, 0, 1]] * n,
        linkInertialFramePositions=[[0, 0.01, 0]] * n, linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
        linkParentIndices=list(range(n)), linkJointTypes=[p.JOINT_FIXED] * n, linkJointAxis=[[0, 0, 1]] * n,
        physicsClientId=client)
    scene = Scene(start_server=False)
    scene.mirror(client=client, bodies=[body])
    poses = scene.poses()
    for link in range(n):
        z = poses[f"/meshcat/pitrepro/body{body}/link{link}/link0"][2, 3]
        assert z == pytest.approx(0.5 + 0.1 * (link + 1), abs=1e-6)  # PyBullet link states are float32
    # moving the body moves the mirror
    p.resetBasePositionAndOrientation(body, [0.2, 0, 0.0], [0, 0, 0, 1], physicsClientId=client)
    assert scene.poses()[f"/meshcat/pitrepro/body{body}/link2/link0"][2, 3] == pytest.approx(0.3, abs=1e-6)


def test_animation_static_html_and_iframe(client):
    body = p.createMultiBody(0, -1, p.createVisualShape(p.GEOM_SPHERE, radius=0.05, physicsClientId=client),
                             physicsClientId=client)
    scene = Scene(start_server=False, fps=10)
    with pytest.raises(ValueError, match="no animation"):
        scene.publish_animation()
    scene.mirror(client=client)
    for k in range(5):
        p.resetBasePositionAndOrientation(body, [0.1 * k, 0, 0], [0, 0, 0, 1], physicsClientId=client)
        assert scene.capture() == k
    scene.publish_animation(repetitions=2)
    page = scene.static_html()
    assert "MeshCat.Viewer" in page and "handle_command_bytearray" in page
    animation = [c for c in decoded_commands(page) if c["type"] == "set_animation"]
    assert len(animation) == 1 and animation[0]["options"]["repetitions"] == 2
    clip = animation[0]["animations"][0]["clip"]
    assert clip["fps"] == 10
    position_track = next(t for t in clip["tracks"] if t["name"] == ".position")
    np.testing.assert_allclose([key["value"][0] for key in position_track["keys"]], [0, 0.1, 0.2, 0.3, 0.4])
    frame = scene.iframe_html(height=300)
    assert frame.startswith('<iframe srcdoc="') and 'height: 300px' in frame
    srcdoc = frame[len('<iframe srcdoc="'):frame.index('" style=')]
    assert '"' not in srcdoc and html.unescape(srcdoc) == page
    shown = scene.show()
    assert type(shown).__name__ == "HTML"


def test_fast_mode_skips_the_server_unless_forced(monkeypatch):
    monkeypatch.setenv("PITREPRO_FAST", "1")
    scene = Scene()
    assert not scene.wait_for_server(5.0) and scene.url is None  # no server started: no wait
    scene.close()
    live = Scene(force=True)
    try:
        assert live.wait_for_server(30.0), live.server_error
        assert live.url.startswith("http://127.0.0.1")
    finally:
        live.close()
    assert live.url is None


def test_the_live_link_works_when_the_constructor_returns(monkeypatch):
    import urllib.request

    monkeypatch.setenv("PITREPRO_FAST", "1")
    live = Scene(force=True)  # waits for the server it starts
    try:
        assert live.url is not None, live.server_error
        with urllib.request.urlopen(live.url, timeout=10) as response:  # no retry: it must answer now
            assert response.status == 200 and b"<html" in response.read(2000).lower()
        link = live.live_link(timeout=0.0).data
        assert f'href="{live.url}"' in link and "unavailable" not in link
    finally:
        live.close()
    offline = Scene(start_server=False).live_link().data
    assert "href" not in offline and "No live Meshcat server" in offline


def test_bad_arguments():
    with pytest.raises(ValueError, match="fps"):
        Scene(start_server=False, fps=0)
    with pytest.raises(ValueError, match="wait"):
        Scene(start_server=False, wait=-1.0)
    with pytest.raises(ValueError, match="client"):
        Scene(start_server=False).mirror()


def test_mirrors_the_fr3_world_with_light_meshes():
    from pitrepro.sim.scene import demo_wire
    from pitrepro.sim.world import World, WorldConfig

    with World(WorldConfig(tool="ring")) as world:
        world.add_rod(demo_wire(), radius=0.005)
        scene = Scene(world, start_server=False)
        assert scene.skipped == []
        bodies = {int(re.match(r"/meshcat/pitrepro/body(\d+)/", path).group(1)) for path in scene.poses()}
        assert bodies == set(world.bodies)
        # the ring tool's shapes sit at the tool frame of the world
        tool_p, _ = world.tool_pose()
        tool_nodes = [T for path, T in scene.poses().items() if f"link{world.tool_link}/" in path]
        assert len(tool_nodes) >= 16
        centre = np.mean([T[:3, 3] for T in tool_nodes[:16]], axis=0)
        np.testing.assert_allclose(centre, tool_p, atol=1e-3)
        page = scene.static_html()
        assert len(page) < 5e6  # the 1-2 MB Panda visual meshes were replaced by the collision meshes


def test_camera_position_and_target_are_recorded_in_the_static_page():
    scene = Scene(start_server=False)
    scene.set_camera((1.0, -2.0, 0.5), target=(0.1, 0.2, 0.3))
    scene.set_camera((1.5, -1.0, 0.8), target=(0.5, 0.0, 0.3))  # the latest setting wins
    commands = decoded_commands(scene.static_html())
    props = [c for c in commands if c["type"] == "set_property"]
    assert props[-1]["path"] == "/Cameras/default/rotated/<object>" and props[-1]["property"] == "position"
    # relative to the target, in Meshcat's y-up camera frame: world (x, y, z) -> (x, z, -y)
    np.testing.assert_allclose(props[-1]["value"], [1.0, 0.5, 1.0])
    root = [c for c in commands if c["type"] == "set_transform" and c["path"] == "/meshcat/pitrepro"]
    np.testing.assert_allclose(np.array(root[-1]["matrix"]).reshape(4, 4).T[:3, 3], [-0.5, 0.0, -0.3])
    with pytest.raises(ValueError, match="finite"):
        scene.set_camera((np.nan, 0, 0))
    with pytest.raises(ValueError, match="target"):
        scene.set_camera(target=(0, 0))
    with pytest.raises(ValueError, match="zero"):
        scene.set_camera(direction=(0, 0, 0))


@pytest.mark.slow
def test_commands_right_after_starting_the_server_in_a_fresh_process():
    """First import of meshcat races with the server thread unless Scene imports it up front."""
    import subprocess
    import sys

    code = ("from pitrepro.viz import Scene\n"
            "s = Scene(force=True, wait=0)\n"
            "s.set_camera((1.0, -1.0, 1.0))\n"
            "assert s.wait_for_server(30.0), s.server_error\n"
            "s.close()\n"
            "print('ok')\n")
    for _ in range(4):  # the race showed in about one fresh process in three before the fix
        result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
        assert result.returncode == 0 and "ok" in result.stdout, result.stderr[-2000:]


def _project(points, position, target, fov_deg, aspect):
    """Normalised screen coordinates (x / half-width, y / half-height) of world points seen by a z-up camera."""
    forward = (target - position) / np.linalg.norm(target - position)
    right = np.cross(forward, [0, 0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rel = np.asarray(points) - position
    depth = rel @ forward
    assert np.all(depth > 0), "a point is behind the camera"
    tan_v = np.tan(np.radians(fov_deg) / 2)
    return np.column_stack([(rel @ right) / depth / (tan_v * aspect), (rel @ up) / depth / tan_v])


def _corners(lower, upper):
    return np.array([[x, y, z] for x in (lower[0], upper[0]) for y in (lower[1], upper[1])
                     for z in (lower[2], upper[2])])


def test_frame_box_keeps_every_corner_in_view_and_is_tight():
    from pitrepro.viz import MESHCAT_FOV_DEG, frame_box, view_direction

    rng = np.random.default_rng(7)
    for _ in range(50):
        lower = rng.uniform(-1, 1, 3)
        upper = lower + rng.uniform(0.01, 0.5, 3)
        direction = rng.normal(size=3)
        fill, aspect = rng.uniform(0.3, 1.0), rng.uniform(0.5, 3.0)
        position = frame_box((lower, upper), direction, fill=fill, aspect=aspect, min_distance=0.0)
        target = 0.5 * (lower + upper)
        np.testing.assert_allclose(np.cross(position - target, direction), 0, atol=1e-9)  # on the given line
        assert (position - target) @ direction > 0
        screen = np.abs(_project(_corners(lower, upper), position, target, MESHCAT_FOV_DEG, aspect))
        assert screen.max() <= fill + 1e-9  # every corner within the filled part of the view
        assert screen.max() == pytest.approx(fill, rel=1e-6)  # and no farther than needed
    # the default direction looks across a long box (a rod along x) ...
    rod = ([0.3, -0.01, 0.4], [0.6, 0.01, 0.45])
    e = np.radians(30)
    np.testing.assert_allclose(view_direction(rod, elevation_deg=30), [0, -np.cos(e), np.sin(e)], atol=1e-12)
    # ... and from where the arm is not between the camera and the task
    centre = np.array([0.45, 0.0, 0.425])
    arm = centre + np.column_stack([np.linspace(-0.1, 0.1, 21), np.full(21, -0.06), np.full(21, 0.02)])
    from pitrepro.viz import occlusion

    blocked = frame_box(rod, [0, -np.cos(e), np.sin(e)])
    assert occlusion(rod, blocked, centre, arm) > 0.5
    assert occlusion(rod, blocked, centre, arm + [0, 0.12, 0]) == 0  # the same arm behind the rod
    d = view_direction(rod, arm, elevation_deg=30)
    assert occlusion(rod, frame_box(rod, d), centre, arm) == 0
    assert d[1] > 0  # seen from the other side
    np.testing.assert_allclose(np.linalg.norm(d), 1.0)
    with pytest.raises(ValueError, match="order"):
        frame_box(([0, 0, 1], [0, 0, 0]), [1, 0, 0])
    with pytest.raises(ValueError, match="direction"):
        frame_box(([0, 0, 0], [1, 1, 1]), [0, 0, 0])
    with pytest.raises(ValueError, match="fill"):
        frame_box(([0, 0, 0], [1, 1, 1]), [1, 0, 0], fill=1.5)


def test_default_camera_frames_the_ring_and_rod_not_the_robot():
    """Notebook 03's scene: the task box is the rod and the ring; the robot base is out of it."""
    from pitrepro.experiments.rod import RodScenario, build_world
    from pitrepro.viz import MESHCAT_FOV_DEG

    world = build_world(RodScenario(tilt_deg=3.0, nu=0.02, travel=0.12))[0]
    with world:
        scene = Scene(world, start_server=False)
        lower, upper = scene.task_box
        tool_p, _ = world.tool_pose()
        assert np.all(lower <= tool_p) and np.all(tool_p <= upper)
        robot_base = np.array(p.getBasePositionAndOrientation(world.robot_id, physicsClientId=world.client)[0])
        assert not np.all((lower <= robot_base) & (robot_base <= upper))
        position, target = scene.camera_pose()
        np.testing.assert_allclose(target, 0.5 * (lower + upper))
        screen = np.abs(_project(_corners(lower, upper), position, target, MESHCAT_FOV_DEG, 2.0))
        assert 0.75 < screen.max() <= 0.8 + 1e-9  # the task fills the default 80 % of the view
        # the ring (tool link) alone spans a good part of the view, not a few pixels
        ring_lower, ring_upper = (np.array(v) for v in p.getAABB(world.robot_id, world.tool_link,
                                                                  physicsClientId=world.client))
        ring = _project(_corners(ring_lower, ring_upper), position, target, MESHCAT_FOV_DEG, 2.0)
        assert np.ptp(ring[:, 1]) * 480 / 2 > 60  # pixels of a 480 px high view (12 px with the old camera)
        page = scene.static_html()
    commands = decoded_commands(page)
    shifts = {c["path"]: np.array(c["matrix"]).reshape(4, 4).T for c in commands if c["type"] == "set_transform"
              and c["path"] in ("/meshcat/pitrepro", "/Grid", "/Axes")}
    assert set(shifts) == {"/meshcat/pitrepro", "/Grid", "/Axes"}
    for T in shifts.values():  # the scene is shifted so that the orbit centre (origin) is the target
        np.testing.assert_allclose(T[:3, 3], -target)
    camera = [c for c in commands if c["type"] == "set_property"][-1]
    x, y, z = position - target
    np.testing.assert_allclose(camera["value"], [x, z, -y])
