"""Tests of the PyBullet FR3 model and world (pitrepro.sim)."""

import numpy as np
import pybullet as p
import pytest

from pitrepro import quaternion as Q
from pitrepro.sim import fr3, scene
from pitrepro.sim.world import SimulationDiverged, World, WorldConfig, tool_shapes
from pitrepro.wire import Arc, Line, Wire

PANDA_LOWER = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])


def _dh_flange(q):
    """Independent forward kinematics: Franka's modified (Craig) DH table, flange frame (4, 4)."""
    a = [0, 0, 0, 0.0825, -0.0825, 0, 0.088]
    d = [0.333, 0, 0.316, 0, 0.384, 0, 0]
    alpha = [0, -np.pi / 2, np.pi / 2, np.pi / 2, -np.pi / 2, np.pi / 2, np.pi / 2]

    def link(a_i, d_i, alpha_i, theta):
        ca, sa, ct, st = np.cos(alpha_i), np.sin(alpha_i), np.cos(theta), np.sin(theta)
        # RotX(alpha) TransX(a) RotZ(theta) TransZ(d)
        return np.array([[ct, -st, 0, a_i], [st * ca, ct * ca, -sa, -d_i * sa], [st * sa, ct * sa, ca, d_i * ca],
                         [0, 0, 0, 1]])

    T = np.eye(4)
    for i in range(7):
        T = T @ link(a[i], d[i], alpha[i], q[i])
    return T @ link(0, 0.107, 0, 0)


@pytest.fixture(scope="module")
def world():
    w = World(WorldConfig(tool="ring"))
    yield w
    w.close()


def _random_q(rng):
    margin = 0.05
    return rng.uniform(fr3.JOINT_LIMITS_LOWER + margin, fr3.JOINT_LIMITS_UPPER - margin)


def test_forward_kinematics_matches_dh_table(world):
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = _random_q(rng)
        world.reset(q)
        ls = p.getLinkState(world.robot_id, fr3.FLANGE_LINK, computeForwardKinematics=1,
                            physicsClientId=world.client)
        link_q = Q.from_xyzw(ls[5])  # the flange frame is a constant pose in the (merged) link's frame
        flange_p = np.array(ls[4]) + Q.rotate(link_q, fr3.FLANGE_IN_LINK[0])
        flange_q = Q.multiply(link_q, fr3.FLANGE_IN_LINK[1])
        T = _dh_flange(q)
        assert np.linalg.norm(flange_p - T[:3, 3]) <= 1e-6
        # PyBullet returns link poses in single precision: compare with an accurate small-angle metric
        angle = Q.angle_between(flange_q, Q.quaternion_from_matrix(T[:3, :3]))
        assert angle <= 1e-6


def test_tcp_is_hand_tcp_plus_tool_offset():
    with World(WorldConfig(tool=None)) as w:
        q = fr3.HOME_Q
        w.reset(q)
        T = _dh_flange(q)
        state = w.robot.read()
        assert np.allclose(state.position, T[:3, 3] + T[:3, 2] * fr3.HAND_TCP_Z, atol=1e-6)
        # the hand (and its TCP frame) is rotated by -pi/4 about the flange z axis
        R = Q.matrix_from_quaternion(state.quaternion)
        Rz = np.array([[np.cos(-np.pi / 4), -np.sin(-np.pi / 4), 0], [np.sin(-np.pi / 4), np.cos(-np.pi / 4), 0],
                       [0, 0, 1]])
        assert np.allclose(R, T[:3, :3] @ Rz, atol=1e-6)
        assert np.allclose(state.wrench, 0.0)


def test_limits_are_fr3_not_panda(world):
    for j in range(7):
        info = p.getJointInfo(world.robot_id, j, physicsClientId=world.client)
        assert info[8] == pytest.approx(fr3.JOINT_LIMITS_LOWER[j])
        assert info[9] == pytest.approx(fr3.JOINT_LIMITS_UPPER[j])
        assert info[10] == pytest.approx(fr3.TORQUE_LIMITS[j])
        assert info[11] == pytest.approx(fr3.VELOCITY_LIMITS[j])
    assert np.all(np.abs(fr3.JOINT_LIMITS_LOWER - PANDA_LOWER) > 3e-3)
    assert fr3.JOINT_LIMITS_LOWER[5] == pytest.approx(0.5445) and fr3.JOINT_LIMITS_UPPER[3] == pytest.approx(-0.1518)
    assert np.all(world.robot.torque_limits == fr3.TORQUE_LIMITS)


def _tensor(inertia):
    ixx, iyy, izz, ixy, ixz, iyz = inertia
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def test_inertias_come_from_the_file(world):
    for j in range(7):
        if j < 6:
            mass, com, inertia = fr3.LINK_INERTIALS[j + 1]
        else:  # arm link 7 with the hand and the fingers merged in
            mass, com, inertia = _merged_link7_inertial()
            assert mass == pytest.approx(fr3.LINK_INERTIALS[7][0] + fr3.HAND_MASS + 2 * fr3.FINGER_MASS)
        info = p.getDynamicsInfo(world.robot_id, j, physicsClientId=world.client)
        assert info[0] == pytest.approx(mass)
        assert np.allclose(info[3], com, atol=1e-9)
        assert np.allclose(np.sort(info[2]), np.sort(np.linalg.eigvalsh(_tensor(inertia))), rtol=1e-4, atol=1e-9)


def _merged_link7_inertial():
    """Link 7 + hand + fingers in the link-7 frame, by point-mass sums of each body's inertia (independent check)."""
    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    flange = np.array([0.0, 0.0, 0.107])
    hand_R = rz(-np.pi / 4)
    bodies = [(*fr3.LINK_INERTIALS[7], np.eye(3), np.zeros(3)),
              (fr3.HAND_MASS, fr3.HAND_COM, fr3.HAND_INERTIA, hand_R, flange)]
    for sign, yaw in ((1, 0.0), (-1, np.pi)):
        bodies.append((fr3.FINGER_MASS, (0, 0.01, 0.02), (2.3e-6, 2.3e-6, 7.5e-7, 0, 0, 0), hand_R @ rz(yaw),
                       flange + hand_R @ [0, sign * fr3.FINGER_OPENING / 2, fr3.FINGER_Z]))
    # each body as 6 point masses (m/6 at com +- a_k e_k along its principal axes) with the same inertia tensor;
    # the inertia of the union about its centre of mass is then a plain sum over points
    points, masses = [], []
    for m, c, inertia, R, t in bodies:
        values, axes = np.linalg.eigh(_tensor(inertia))
        second = (values.sum() / 2 - values) / m  # second moments  sum_i m_i x_k^2 / m  along each principal axis
        centre = R @ np.asarray(c) + t
        for k in range(3):
            for s in (1, -1):
                points.append(centre + s * np.sqrt(3 * second[k]) * (R @ axes[:, k]))
                masses.append(m / 6)
    points, masses = np.array(points), np.array(masses)
    mass = masses.sum()
    com = masses @ points / mass
    d = points - com
    tensor = sum(mi * (di @ di * np.eye(3) - np.outer(di, di)) for mi, di in zip(masses, d))
    return mass, com, (tensor[0, 0], tensor[1, 1], tensor[2, 2], tensor[0, 1], tensor[0, 2], tensor[1, 2])


def test_combine_inertials_matches_a_split_box():
    """Two halves of a box (each about its own centre, one rotated by pi about z) give the whole box."""
    m, a, b, c = 2.0, 0.3, 0.2, 0.1  # full box: mass and edge lengths along x, y, z

    def box(mass, x, y, z):
        return (mass * (y * y + z * z) / 12, mass * (x * x + z * z) / 12, mass * (x * x + y * y) / 12, 0, 0, 0)

    half = box(m / 2, a / 2, b, c)
    flip = np.diag([-1.0, -1.0, 1.0])
    mass, com, inertia = fr3.combine_inertials([(m / 2, (a / 4, 0, 0), half, np.eye(3), (0.5, 0.0, 0.0)),
                                                (m / 2, (a / 4, 0, 0), half, flip, (0.5, 0.0, 0.0))])
    assert mass == pytest.approx(m)
    assert np.allclose(com, [0.5, 0.0, 0.0], atol=1e-12)
    assert np.allclose(inertia, box(m, a, b, c), rtol=1e-12, atol=1e-15)


def test_urdf_is_cached_by_content_and_uses_installed_meshes(tmp_path, monkeypatch):
    monkeypatch.setenv("PITREPRO_CACHE", str(tmp_path))
    a = fr3.urdf_path()
    assert fr3.urdf_path() == a
    b = fr3.urdf_path("<!-- changed -->")
    assert a != b and len(list(tmp_path.glob("fr3-*.urdf"))) == 2
    text = open(a).read()
    meshes = [line.split('filename="')[1].split('"')[0] for line in text.splitlines() if 'filename="' in line]
    assert meshes and all(m.startswith(str(fr3.mesh_dir())) for m in meshes)


def _hold(world, n, extra=None):
    robot = world.robot
    for _ in range(n):
        state = robot.read()
        tau = state.gravity if extra is None else state.gravity + extra(state)
        robot.command(tau)
        robot.step()
    return robot.read()


@pytest.mark.parametrize("tool", ["ring", "rod_tip"])
def test_wrist_sensor_reads_tool_weight(tool):
    config = WorldConfig(tool=tool, tool_mass=0.35, grasp_offset_position=(0.002, -0.001, 0.001),
                         grasp_offset_rpy=(0.02, -0.03, 0.05))
    rng = np.random.default_rng(5)
    with World(config) as w:
        for _ in range(3):
            w.reset(fr3.HOME_Q + rng.uniform(-0.4, 0.4, 7))
            state = _hold(w, 200)
            weight = config.tool_mass * config.gravity
            assert np.linalg.norm(state.wrench[:3]) == pytest.approx(weight, rel=0.02)
            # tool frame -> world: the force points down
            f_world = Q.rotate(state.quaternion, state.wrench[:3])
            assert np.allclose(f_world, [0, 0, -weight], atol=0.02 * weight)
            assert np.allclose(state.wrench, w.tool_gravity_wrench(), atol=1e-3)


def test_gravity_torques_hold_the_arm(world):
    world.reset(fr3.HOME_Q)
    state = _hold(world, 500)
    assert np.max(np.abs(state.q - fr3.HOME_Q)) < 1e-6
    world.reset(fr3.HOME_Q)
    state = world.robot.read()
    world.robot.command(np.zeros(7))
    for _ in range(100):
        world.robot.step()
    assert np.max(np.abs(world.robot.read().q - fr3.HOME_Q)) > 1e-3  # without them it falls


def test_jacobian_and_twist_match_finite_differences(world):
    rng = np.random.default_rng(7)
    q = _random_q(rng)
    world.reset(q)
    s0 = world.robot.read()
    dq = rng.normal(size=7) * 1e-3
    world.reset(q - dq / 2)
    s1 = world.robot.read()
    world.reset(q + dq / 2)
    s2 = world.robot.read()
    # central differences: O(|dq|^3) ~ 1e-9 plus single-precision link poses ~ 1e-7; a wrong Jacobian point
    # (e.g. the centre-of-mass frame) is off by ~ 1e-5
    assert np.allclose(s0.jacobian[:3] @ dq, s2.position - s1.position, atol=3e-7)
    rotvec = Q.to_rotation_vector(Q.multiply(s2.quaternion, Q.conjugate(s1.quaternion)))
    assert np.allclose(s0.jacobian[3:] @ dq, rotvec, atol=3e-7)
    # the reported twist is J dq
    world.reset(q)
    p.resetJointStatesMultiDof(world.robot_id, list(range(7)), [[v] for v in q], [[v] for v in dq * 1e3],
                               physicsClientId=world.client)
    world.robot._state = None
    world._joints = None
    s3 = world.robot.read()
    assert np.allclose(s3.linear_velocity, s3.jacobian[:3] @ s3.dq) and np.allclose(s3.dq, dq * 1e3, atol=1e-6)
    M = s0.mass_matrix  # computed when read (after the world moved on): that of the joint positions of s0
    assert M.shape == (7, 7) and np.allclose(M, M.T, atol=1e-9) and np.all(np.linalg.eigvalsh(M) > 0)
    world.reset(s0.q)
    assert np.array_equal(world.robot.read().mass_matrix, M)
    assert not np.array_equal(s1.mass_matrix, M)  # s1 was read at q - dq / 2


def test_command_saturates_and_rejects_bad_input(world):
    world.reset(fr3.HOME_Q)
    world.robot.command(np.full(7, 1e3))
    assert np.allclose(world.robot.tau, fr3.TORQUE_LIMITS)
    world.robot.command(-np.full(7, 1e3))
    assert np.allclose(world.robot.tau, -fr3.TORQUE_LIMITS)
    with pytest.raises(ValueError, match="NaN"):
        world.robot.command(np.array([0, 0, np.nan, 0, 0, 0, 0]))
    with pytest.raises(ValueError, match="shape"):
        world.robot.command(np.zeros(6))
    assert np.allclose(world.robot.tau, -fr3.TORQUE_LIMITS)  # a rejected command changes nothing
    with pytest.raises(ValueError, match="NaN or inf"):
        world.robot.command([0.0, np.inf, 0.0, 0.0, 0.0, 0.0, 0.0])  # a list, converted
    # the compiled saturation is Python's min(max(v, -limit), limit), value for value
    rng = np.random.default_rng(12)
    for _ in range(100):
        tau = rng.normal(size=7) * 60.0
        world.robot.command(tau)
        assert world.robot.tau.tolist() == [min(max(v, -lim), lim) for v, lim in zip(tau.tolist(), fr3.TORQUE_LIMITS)]


def test_divergence_stops_with_a_clear_error():
    with World(WorldConfig(tool=None, gravity=0.0, divergence_factor=0.5)) as w:
        w.robot.command(fr3.TORQUE_LIMITS)
        with pytest.raises(SimulationDiverged, match="exceeds"):
            for _ in range(2000):
                w.robot.step()


def test_reset_tcp_places_nominal_and_actual_frames():
    config = WorldConfig(tool="ring", grasp_offset_position=(0.0, 0.001, -0.002), grasp_offset_rpy=(0.0, 0.05, 0.0))
    with World(config) as w:
        target_p = np.array([0.45, 0.05, 0.35])
        target_q = Q.multiply(Q.from_rotation_vector([0, 0, 0.3]), np.array([0.0, 1.0, 0.0, 0.0]))
        w.reset_tcp(target_p, target_q)
        state = w.robot.read()
        assert np.linalg.norm(state.position - target_p) < 1e-5
        assert Q.angle_between(state.quaternion, target_q) < 1e-4
        tool_p, tool_q = w.tool_pose()
        assert np.allclose(tool_p, target_p + Q.rotate(target_q, config.grasp_offset_position), atol=1e-5)
        w.reset_tcp(target_p, target_q, actual=True)
        tool_p, tool_q = w.tool_pose()
        assert np.linalg.norm(tool_p - target_p) < 1e-5 and Q.angle_between(tool_q, target_q) < 1e-4
        with pytest.raises(ValueError, match="not reachable"):
            w.reset_tcp([2.0, 0.0, 0.5], target_q)


def _reference_ik(model, target_p, target_q, q_pref, end, tolerance=1e-7, max_iterations=200):
    """The damped least-squares IK of World.reset_tcp written in numpy (the reference of the compiled one)."""
    lower, upper = fr3.JOINT_LIMITS_LOWER + 1e-3, fr3.JOINT_LIMITS_UPPER - 1e-3
    q = np.clip(q_pref, lower, upper)
    for iteration in range(max_iterations):
        cp, cq, J, _, _ = model.state(q, np.zeros(7), end=end)
        error = np.concatenate([target_p - cp, Q.to_rotation_vector(Q.multiply(target_q, Q.conjugate(cq)))])
        late = iteration > max_iterations // 2
        if late and np.linalg.norm(error[:3]) < tolerance and np.linalg.norm(error[3:]) < 10 * tolerance:
            break
        JJt = J @ J.T + (1e-8 if late else 1e-4) * np.eye(6)
        dq = J.T @ np.linalg.solve(JJt, error)
        if not late:
            dq += 0.1 * (np.eye(7) - J.T @ np.linalg.solve(JJt, J)) @ (q_pref - q)
        q = np.clip(q + dq, lower, upper)
    return q


def test_the_compiled_ik_follows_its_numpy_reference_and_reaches_the_tolerance():
    """World.reset_tcp's compiled iteration against the same iteration in numpy, over random reachable poses of
    the TCP and of the tool's frame: the same joints (to 1e-9 rad: the same steps, rounded differently), the pose
    within 1e-7 m; bad input is named."""
    rng = np.random.default_rng(21)
    with World(WorldConfig(tool="ring", visual_shapes=False)) as w:
        for k in range(12):
            q_true = fr3.HOME_Q + rng.uniform(-0.4, 0.4, 7)
            end = bool(k % 2)
            target_p, target_q, _, _, _ = w.model.state(q_true, np.zeros(7), end=end)
            q = w.reset_tcp(target_p, target_q, actual=end)
            np.testing.assert_allclose(q, _reference_ik(w.model, target_p, target_q, fr3.HOME_Q.copy(), end),
                                       atol=1e-9)
            p_reached = (w.tool_pose() if end else w.tcp_pose())[0]
            assert np.linalg.norm(p_reached - target_p) < 1e-6
        with pytest.raises(ValueError, match="q_start"):
            w.reset_tcp(target_p, target_q, q_start=[0.0] * 6)
        with pytest.raises(ValueError, match="q_start"):
            w.reset_tcp(target_p, target_q, q_start=[np.nan] * 7)
        with pytest.raises(ValueError, match="NaN"):
            w.reset_tcp([np.nan, 0.0, 0.3], target_q)


def test_rod_keeps_every_capsule_and_follows_the_wire():
    wire = Wire([Line(0.1), Arc(0.3, 0.1)])
    starts, ends = scene.rod_pieces(wire, max_sag=2e-4)
    assert len(starts) > 16
    mid = 0.5 * (starts + ends)
    # every chord midpoint lies within the sag tolerance of the curve
    s = np.linspace(0, wire.length, 3001)
    curve = wire.point(s)
    dist = np.min(np.linalg.norm(mid[:, None] - curve[None], axis=-1), axis=1)
    assert np.max(dist) <= 2.1e-4
    with World(WorldConfig(tool=None)) as w:
        rod = w.add_rod(wire.placed((0.4, 0, 0.2), (1, 0, 0, 0)), radius=0.005)
        # more than 16 capsules: split into pieces of at most 16 (createCollisionShapeArray drops the rest)
        assert len(rod.ids) == -(-len(starts) // scene.MAX_SHAPES_PER_PIECE)
        kept = sum(len(p.getCollisionShapeData(b, -1, physicsClientId=w.client)) for b in rod.ids)
        assert kept == len(starts)
        assert set(rod.ids) <= set(w.bodies)
        rod.set_pose([0.5, 0.1, 0.3], Q.from_rotation_vector([0, 0, 0.2]))
        position, quaternion = rod.pose()
        assert np.allclose(position, [0.5, 0.1, 0.3]) and Q.angle_between(quaternion, Q.from_rotation_vector(
            [0, 0, 0.2])) < 1e-9
        assert np.allclose(rod.current_wire().point(0.0), [0.5, 0.1, 0.3])
        for b, (com_p, com_q) in zip(rod.ids, rod.inertials):  # every piece moved with the rod
            piece_p, piece_q = p.getBasePositionAndOrientation(b, physicsClientId=w.client)  # its centre of mass
            assert np.allclose(piece_p, position + Q.rotate(quaternion, com_p))
            assert Q.angle_between(Q.from_xyzw(piece_q), Q.multiply(quaternion, com_q)) < 1e-9


def test_ring_is_a_capsule_torus_with_the_nominal_clearance():
    """The ring's inner surface is at the inner radius mid-segment and at most 0.17 mm further out at the joints;
    centred on a straight rod along its axis, the closest gap is the nominal 1.5 mm clearance."""
    config = WorldConfig(tool="ring")
    r, w = config.ring_inner_radius, config.ring_wall
    shapes, _, _ = tool_shapes(config)
    capsules = [s for s in shapes if s[0] == "capsule"]
    assert len(capsules) == config.ring_segments
    for _, (radius, length), centre, quaternion in capsules:
        assert radius == w / 2 and abs(centre[0]) < 1e-15  # in the ring plane (object x = ring axis)
        assert abs(np.linalg.norm(centre) - radius - r) < 1e-12  # mid-segment: exactly the inner radius
        for sign in (1, -1):
            end = centre + sign * Q.rotate(quaternion, [0.0, 0.0, length / 2])
            assert abs(end[0]) < 1e-15
            inner = np.linalg.norm(end) - radius  # joint between neighbours
            assert r < inner <= r + (r + w / 2) * (1 / np.cos(np.pi / config.ring_segments) - 1) + 1e-12
    with World(config) as world:
        position, quaternion = world.tcp_pose()
        wire = Wire([Line(0.2)], position - 0.1 * Q.rotate(quaternion, [1.0, 0.0, 0.0]), quaternion)
        rod = world.add_rod(wire, radius=0.005)
        gaps = [pt[8] for body in rod.ids for pt in p.getClosestPoints(
            world.robot_id, body, 0.01, linkIndexA=world.tool_link, physicsClientId=world.client)]
        assert abs(min(gaps) - (r - 0.005)) < 1e-5


def test_compound_bodies_reject_bad_shapes():
    with World(WorldConfig(tool=None)) as w:
        with pytest.raises(ValueError, match="unknown shape kind"):
            scene.create_compound_bodies(w.client, [("cone", (0.1, 0.2), (0, 0, 0), (1, 0, 0, 0))], (0, 0, 0),
                                         (1, 0, 0, 0))
        with pytest.raises(ValueError, match="positive"):
            scene.create_compound_bodies(w.client, [("box", (0.1, 0.0, 0.1), (0, 0, 0), (1, 0, 0, 0))], (0, 0, 0),
                                         (1, 0, 0, 0))
        with pytest.raises(ValueError, match="no shapes"):
            scene.create_compound_bodies(w.client, [], (0, 0, 0), (1, 0, 0, 0))


def _push_down(world, force):
    """Hold the TCP still and push with ``force`` (world, N) by adding J^T F to gravity compensation."""
    start = world.robot.read()

    def extra(state):
        e = start.position - state.position
        f = 2000 * e - 60 * state.linear_velocity + force
        eo = Q.to_rotation_vector(Q.multiply(start.quaternion, Q.conjugate(state.quaternion)))
        m = 30 * eo - 1.0 * state.angular_velocity
        return state.jacobian.T @ np.concatenate([f, m]) - 0.5 * state.dq

    return extra


def test_contact_wrench_matches_sensor_and_push():
    with World(WorldConfig(tool="rod_tip")) as w:
        down = np.array([np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0])  # object x (the peg axis) down
        w.reset_tcp([0.45, 0.0, 0.2005], down)
        box = w.add_box([0.05, 0.05, 0.01], [0.45, 0.0, 0.19])
        push = np.array([0.0, 0.0, -5.0])
        start = w.robot.read().position
        state = _hold(w, 800, _push_down(w, push))
        contact = w.contact_wrench(box)
        # static equilibrium: the box balances the commanded spring force plus the push
        commanded = 2000 * (start - state.position) + push
        assert np.allclose(contact[:3], -commanded, atol=0.15)
        assert 3.0 < contact[2] < 5.0
        # the wrist sensor (gravity removed, rotated to the world) reads the same contact force
        measured = state.wrench - w.tool_gravity_wrench()
        assert np.allclose(Q.rotate(state.quaternion, measured[:3]), contact[:3], atol=0.05)
        # the peg tip rests on the box top (no collision margin added to the implicit cylinder)
        assert abs(state.position[2] - 0.2) < 1e-4
        assert w.penetration(box) < 3e-4


def _ring_run(config, n=600):
    w = World(config)
    wire = scene.demo_wire()
    w.add_rod(wire, radius=0.005)
    w.reset_tcp(*wire.frame(0.02), actual=True)
    positions, quaternions = wire.frame(0.02 + 0.05 * config.dt * np.arange(n))
    qs = []
    for k in range(n):
        state = w.robot.read()
        R = Q.matrix_from_quaternion(quaternions[k])
        f = 500 * (positions[k] - state.position) - 40 * state.linear_velocity + 2.0 * R[:, 1]
        m = -0.5 * state.angular_velocity
        w.robot.command(state.jacobian.T @ np.concatenate([f, m]) + state.gravity)
        w.robot.step()
        qs.append(state.q)
    penetration = w.penetration(w.environment[0])
    contact = w.contact_wrench(w.environment[0])
    w.close()
    return np.array(qs), penetration, contact


def test_ring_on_rod_is_deterministic_and_tight():
    a, pen_a, contact_a = _ring_run(WorldConfig(seed=1))
    b, pen_b, _ = _ring_run(WorldConfig(seed=1))
    assert np.array_equal(a, b)  # bitwise
    assert np.linalg.norm(contact_a[:3]) > 0.5  # the side force keeps the ring in contact
    assert pen_a < 3e-4


def test_solver_threshold_reaches_pybullet_and_keeps_the_contact():
    """The residual threshold is passed to the solver (PyBullet's default, 1e-7, changes the trajectory's bits),
    and the ring slides along the rod the same way under both: the same joints to 1e-4 rad, contact force and
    penetration alike."""
    a, pen_a, contact_a = _ring_run(WorldConfig(seed=1))
    b, pen_b, contact_b = _ring_run(WorldConfig(seed=1, solver_residual_threshold=1e-7))
    assert WorldConfig().solver_residual_threshold != 1e-7
    assert not np.array_equal(a, b)
    assert np.abs(a - b).max() < 1e-4
    assert abs(np.linalg.norm(contact_a[:3]) - np.linalg.norm(contact_b[:3])) < 0.1 * np.linalg.norm(contact_b[:3])
    assert pen_a < 3e-4 and pen_b < 3e-4


def test_ring_on_a_rod_of_several_pieces_reads_contacts_of_every_piece():
    """A rod of 32 capsules (two PyBullet bodies); the ring held at the piece boundary touches both pieces, the
    contact wrench summed over them equals the wrist sensor, and the cached reading equals a fresh one."""
    demo = scene.demo_wire()
    wire = Wire([Line(0.32)], demo.position, demo.quaternion)
    with World(WorldConfig(tool="ring")) as w:
        rod = w.add_rod(wire, radius=0.005, max_length=0.01)
        assert len(rod.ids) == 2
        target_p, target_q = wire.frame(0.16)  # the boundary between capsule 16 (piece 0) and 17 (piece 1)
        w.reset_tcp(target_p, target_q, actual=True)
        side = Q.matrix_from_quaternion(target_q)[:, 1]
        for _ in range(400):
            state = w.robot.read()
            f = 800 * (target_p - state.position) - 40 * state.linear_velocity + 3.0 * side
            eo = Q.to_rotation_vector(Q.multiply(target_q, Q.conjugate(state.quaternion)))
            m = 20 * eo - 0.5 * state.angular_velocity
            w.robot.command(state.jacobian.T @ np.concatenate([f, m]) + state.gravity - 0.2 * state.dq)
            w.robot.step()
        touched = {pt[2] for pt in w.tool_contacts(rod)}
        assert touched == set(rod.ids)
        state = w.robot.read()
        assert np.array_equal(state.wrench, w.sensor_wrench())  # the reaction cached after the step is current
        contact = w.contact_wrench(rod)
        assert np.linalg.norm(contact[:3]) > 2.0
        measured = state.wrench - w.tool_gravity_wrench()
        assert np.allclose(Q.rotate(state.quaternion, measured[:3]), contact[:3], atol=0.05)


def test_bad_config_is_rejected():
    with pytest.raises(ValueError, match="tool"):
        WorldConfig(tool="hammer")
    with pytest.raises(ValueError, match="dt"):
        WorldConfig(dt=0.0)
    with pytest.raises(ValueError, match="grasp_offset_position"):
        WorldConfig(grasp_offset_position=(0, 0))
    with pytest.raises(ValueError, match="divergence_factor"):
        WorldConfig(divergence_factor=float("nan"))
    for bad in (0, 2.5, -3, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="solver_iterations"):
            WorldConfig(solver_iterations=bad)
    for bad in (0.0, -1e-6, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="solver_residual_threshold"):
            WorldConfig(solver_residual_threshold=bad)


def test_joint_friction_is_coulomb_and_off_by_default():
    moved = {}
    for friction in (0.0, 0.2):
        with World(WorldConfig(tool="ring", joint_friction=friction)) as w:
            for extra in (0.1, 0.3):
                w.reset(fr3.HOME_Q)
                torque = np.zeros(7)
                torque[6] = extra
                state = _hold(w, 100, lambda s: torque)
                moved[friction, extra] = state.q[6] - fr3.HOME_Q[6]
    assert moved[0.0, 0.1] > 0.1 and abs(moved[0.2, 0.1]) < 1e-4  # 0.1 Nm does not break 0.2 Nm of friction
    assert moved[0.2, 0.3] == pytest.approx(moved[0.0, 0.1], rel=0.05)  # 0.3 - 0.2 acts like 0.1 frictionless


def test_moving_the_rod_pushes_the_ring():
    """A kinematic rod motion (the wire's free end moved, Sec. V) is felt by the compliant arm through the ring."""
    with World(WorldConfig(tool="ring")) as w:
        wire = scene.demo_wire()
        rod = w.add_rod(wire, radius=0.005)
        w.reset_tcp(*wire.frame(0.1), actual=True)
        start = w.robot.read().position
        forces = []
        for k in range(1000):
            angle = 0.1 * min(k / 800, 1.0)  # rotate the rod about its clamp by up to 0.1 rad (10 mm at the ring)
            rod.rotate_about_clamp([0.0, 0.0, angle])
            state = w.robot.read()
            f = -100 * state.linear_velocity * 0.3 + 50 * (start - state.position)  # very soft
            m = -0.3 * state.angular_velocity
            w.robot.command(state.gravity + state.jacobian.T @ np.concatenate([f, m]) - 0.3 * state.dq)
            w.robot.step()
            forces.append(np.linalg.norm(w.contact_wrench(rod)[:3]))
        moved = np.linalg.norm(w.robot.read().position - start)
        assert moved > 5e-3  # the ring was carried along with the rod
        assert w.penetration(rod) < 3e-4
        assert max(forces) > 0.1


def test_only_the_tool_collides_unless_arm_collisions():
    """``arm_collisions=False`` (default): a box around the hand is ignored; with ``True`` the hand touches it."""
    for arm_collisions in (False, True):
        with World(WorldConfig(tool="ring", arm_collisions=arm_collisions)) as w:
            hand_p = np.array(p.getLinkState(w.robot_id, fr3.HAND_LINK, physicsClientId=w.client)[4])
            box = w.add_box([0.03, 0.03, 0.03], hand_p)
            p.performCollisionDetection(physicsClientId=w.client)
            links = {pt[3] for pt in p.getContactPoints(w.robot_id, box.ids[0], physicsClientId=w.client)}
            if arm_collisions:
                assert links - {w.tool_link}  # the hand/fingers are in contact with the box
            else:
                assert links <= {w.tool_link}


def test_arm_collisions_do_not_change_the_ring_on_rod_run():
    a, pen_a, _ = _ring_run(WorldConfig(arm_collisions=False), n=300)
    b, pen_b, _ = _ring_run(WorldConfig(arm_collisions=True), n=300)
    assert np.array_equal(a, b) and pen_a == pen_b


def test_ring_slammed_across_its_clearance_stays_tight():
    """Speculative contacts (``contact_breaking_threshold``) stop a ring thrown onto the rod with 60 N.

    Measured peaks (capsule ring): 0.050 / 0.056 mm at the default 0.01 (the same at PyBullet's 0.02; 0.136 / 0.105
    at 0.005).
    """
    for flip in (150, 200):
        with World(WorldConfig(tool="ring")) as w:
            wire = scene.demo_wire()
            rod = w.add_rod(wire, radius=0.005)
            position, quaternion = wire.frame(0.08)
            w.reset_tcp(position, quaternion, actual=True)
            side = Q.matrix_from_quaternion(quaternion)[:, 1]
            deepest, touched = 0.0, False
            for k in range(2 * flip):
                state = w.robot.read()
                f = 60.0 * side * (1 if k < flip else -1) - 5 * state.linear_velocity
                m = -0.5 * state.angular_velocity
                w.robot.command(state.gravity + state.jacobian.T @ np.concatenate([f, m]) - 0.2 * state.dq)
                w.robot.step()
                deepest = max(deepest, w.penetration(rod))
                touched = touched or np.linalg.norm(w.contact_wrench(rod)[:3]) > 10.0
            assert touched and deepest < 1e-4  # 0.105-0.136 mm with the weaker 0.005 or 0.002


def test_driven_rod_moves_at_the_commanded_velocity():
    """A rod driven through its constraints follows a rotation about its clamp with the commanded angular velocity
    (read back from PyBullet), reaching the commanded pose at the end of each step."""
    omega = np.array([0.1, 0.2, np.radians(30)])
    with World(WorldConfig(tool="ring")) as w:
        wire = scene.demo_wire()
        rod = w.add_rod(wire, radius=0.005)
        assert rod.driven and len(rod.constraints) == len(rod.ids)
        for k in range(300):
            rod.drive(omega * (k + 1) * w.config.dt, omega)
            w.robot.command(w.robot.read().gravity)
            w.step()
        v, measured = rod.velocity()
        assert np.allclose(measured, omega, rtol=0.02, atol=1e-3)
        assert np.linalg.norm(v) < 1e-4  # the clamp point stays put
        position, quaternion = rod.pose()
        assert np.linalg.norm(position - wire.position) < 1e-5
        assert Q.angle_between(quaternion, Q.multiply(Q.from_rotation_vector(omega * 0.3), wire.quaternion)) < 1e-4
        # without the velocity, the drive takes it from the previous call and still follows
        for k in range(300, 400):
            rod.drive(omega * (k + 1) * w.config.dt)
            w.robot.command(w.robot.read().gravity)
            w.step()
        assert np.allclose(rod.velocity()[1], omega, rtol=0.02, atol=1e-3)
        with pytest.raises(ValueError, match="NaN"):
            rod.drive([0.0, np.nan, 0.0])
        box = w.add_box([0.01, 0.01, 0.01], [0.6, 0.3, 0.1])
        with pytest.raises(ValueError, match="static"):
            box.drive_pose([0.6, 0.3, 0.1], [1.0, 0.0, 0.0, 0.0])


def _ring_on_swinging_rod(driven, rate_deg=20.0, n=1200):
    """The ring pressed sideways (3 N) against the rod while the rod swings about its clamp (speed ramped up over
    0.2 s): deepest penetration (m) and 99th-percentile contact force (N) while moving."""
    with World(WorldConfig(tool="ring")) as w:
        wire = scene.demo_wire()
        rod = w.add_rod(wire, radius=0.005, driven=driven)
        w.reset_tcp(*wire.frame(0.12), actual=True)
        axis, top = np.array([0.0, 0.0, 1.0]), np.radians(rate_deg)
        penetration, forces = [], []
        for k in range(n):
            t = (k + 1) * w.config.dt
            rate = top * min(t / 0.2, 1.0)
            angle = top * (t ** 2 / 0.4 if t < 0.2 else t - 0.1)
            if driven:
                rod.drive(angle * axis, rate * axis)
            else:
                rod.rotate_about_clamp(angle * axis)
            state = w.robot.read()
            target_p, target_q = rod.current_wire().frame(0.12)
            f = 200 * (target_p - state.position) - 30 * state.linear_velocity + 3.0 * Q.rotate(target_q, [0, 1, 0])
            m = -0.5 * state.angular_velocity
            w.robot.command(state.gravity + state.jacobian.T @ np.concatenate([f, m]) - 0.2 * state.dq)
            w.robot.step()
            penetration.append(w.penetration(rod))
            forces.append(np.linalg.norm(w.contact_wrench(rod)[:3]))
        return max(penetration), float(np.percentile(forces, 99))


@pytest.mark.slow
def test_a_driven_rod_pushes_the_ring_without_penetration_spikes():
    """Moved through the dynamics, the rod's contact with the ring sees its velocity; teleported every step, the
    solver sees penetrations instead (measured at 20 deg/s: see the assertion margins)."""
    driven_depth, driven_p99 = _ring_on_swinging_rod(True)
    teleport_depth, teleport_p99 = _ring_on_swinging_rod(False)
    assert driven_depth < 1e-4  # the contact slop is 0.05 mm
    assert teleport_depth > 2 * driven_depth
    assert driven_p99 < 10.0


@pytest.mark.parametrize("threshold, bound", [(WorldConfig.solver_residual_threshold, 5e-5), (1e-7, 1e-5)])
def test_a_driven_rod_at_rest_holds_a_50_newton_push(threshold, bound):
    """The constraints are stiff: the ring pushing the rod sideways with 50 N, 0.3 m from the clamp, moves it by
    less than 0.05 mm there (a thirtieth of the ring's 1.5 mm clearance; a steel rod of this size would bend by
    millimetres). The solver's residual threshold sets this: PyBullet's default 1e-7 holds it within 0.01 mm."""
    with World(WorldConfig(tool="ring", solver_residual_threshold=threshold)) as w:
        wire = scene.demo_wire()
        rod = w.add_rod(wire, radius=0.005)
        position, quaternion = wire.frame(0.3)
        w.reset_tcp(position, quaternion, actual=True)
        side = Q.rotate(quaternion, [0.0, 1.0, 0.0])
        for k in range(800):
            state = w.robot.read()
            f = 50.0 * min(k / 200, 1.0) * side - 20 * state.linear_velocity
            m = -0.5 * state.angular_velocity
            w.robot.command(state.gravity + state.jacobian.T @ np.concatenate([f, m]) - 0.2 * state.dq)
            w.robot.step()
        assert np.linalg.norm(w.contact_wrench(rod)[:3]) == pytest.approx(50.0, rel=0.02)
        assert np.linalg.norm(rod.current_wire().point(0.3) - wire.point(0.3)) < bound


@pytest.mark.parametrize("threshold, angle_bound", [(WorldConfig.solver_residual_threshold, 1e-4), (1e-7, 3e-5)])
def test_the_pieces_of_a_driven_compound_rod_move_as_one(threshold, angle_bound):
    """A rod of 32 capsules (two PyBullet bodies, each with its own centre of mass and constraint) driven about
    its clamp: both pieces carry the same body frame at every step, to 0.03 mm at the free end (0.01 mm with
    PyBullet's default solver threshold, whose constraint rows iterate longer)."""
    demo = scene.demo_wire()
    wire = Wire([Line(0.32)], demo.position, demo.quaternion)
    omega = np.array([0.0, 0.3, 0.4])
    with World(WorldConfig(tool=None, solver_residual_threshold=threshold)) as w:
        rod = w.add_rod(wire, radius=0.005, max_length=0.01)
        assert len(rod.ids) == 2 and len(rod.constraints) == 2
        assert not np.allclose(rod.inertials[0][0], rod.inertials[1][0])
        for k in range(200):  # speeding up over 0.1 s (a step in velocity would need an unbounded force)
            t = (k + 1) * w.config.dt
            rod.drive(omega * (t ** 2 / 0.2 if t < 0.1 else t - 0.05), omega * min(t / 0.1, 1.0))
            w.robot.command(w.robot.read().gravity)
            w.step()
            frames = []
            for b, (com_p, com_q) in zip(rod.ids, rod.inertials):
                piece_p, piece_q = p.getBasePositionAndOrientation(b, physicsClientId=w.client)
                body_q = Q.multiply(Q.from_xyzw(piece_q), Q.conjugate(com_q))
                frames.append((np.array(piece_p) - Q.rotate(body_q, com_p), body_q))
            assert np.linalg.norm(frames[0][0] - frames[1][0]) < 1e-5
            assert Q.angle_between(frames[0][1], frames[1][1]) < angle_bound
        assert Q.angle_between(rod.pose()[1], Q.multiply(Q.from_rotation_vector(omega * 0.15), wire.quaternion)) < 1e-5


def test_environment_objects_as_data():
    """A driven object of convex shapes added by the world holds still against gravity (its weight is carried)
    and follows drive_pose; a body made elsewhere is added with add_body, which checks its drive's time step."""
    shapes = [("box", (0.03, 0.03, 0.005), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)),
              ("cylinder", (0.01, 0.04), (0.0, 0.0, 0.025), (1.0, 0.0, 0.0, 0.0))]
    with World(WorldConfig(tool=None)) as w:
        body = w.add_shapes(shapes, [0.5, 0.3, 0.2], name="housing", driven=True)
        assert body in w.environment and body.driven
        for k in range(300):
            target = np.array([0.5, 0.3 + 0.05 * (k + 1) * w.config.dt, 0.2])
            body.drive_pose(target, [1.0, 0.0, 0.0, 0.0], [0.0, 0.05, 0.0], [0.0, 0.0, 0.0])
            w.robot.command(w.robot.read().gravity)
            w.step()
        position, quaternion = body.pose()
        assert np.linalg.norm(position - target) < 1e-5 and Q.angle_between(quaternion, [1, 0, 0, 0]) < 1e-5
        assert np.allclose(body.velocity()[0], [0.0, 0.05, 0.0], atol=1e-4)
        other = scene.make_body(w.client, shapes, [0.5, -0.3, 0.2], (1, 0, 0, 0), driven=True, dt=2e-3, erp=0.2)
        with pytest.raises(ValueError, match="dt"):
            w.add_body(other)
        fine = scene.make_body(w.client, shapes, [0.6, -0.3, 0.2], (1, 0, 0, 0), driven=True, dt=w.config.dt,
                               erp=w.config.contact_erp)
        assert w.add_body(fine) is fine
        with pytest.raises(ValueError, match="already"):
            w.add_body(fine)


def test_the_compiled_wrist_reading_is_its_numpy_reference():
    """The compiled wrist reading, alone and inside the per-period state read, computes :func:`wrist_reading` on
    seeded random reactions and sensor frames and on edge cases: no reaction, the sensor frame at the TCP (the
    reading is minus the reaction), a pure force (its moment about the TCP is the lever arm's), a pure moment
    (no force, the moment rotated); the force's magnitude is the reaction's in every frame."""
    from pitrepro.sim import _sensor_kernel as S
    from pitrepro.sim.world import wrist_reading

    rng = np.random.default_rng(31)
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    cases = [(rng.normal(size=6) * 10.0 ** rng.uniform(-3, 3), Q.random(rng), 0.1 * rng.normal(size=3))
             for _ in range(300)]
    cases += [(np.zeros(6), Q.random(rng), 0.1 * rng.normal(size=3)), (rng.normal(size=6), identity, np.zeros(3)),
              (np.array([0.0, 0.0, -2.0, 0.0, 0.0, 0.0]), identity, np.array([0.0, 0.0, 0.05])),
              (np.array([1.0, -2.0, 3.0, 0.0, 0.0, 0.0]), Q.random(rng), np.array([0.02, 0.0, -0.03])),
              (np.array([0.0, 0.0, 0.0, 0.5, -0.2, 0.1]), Q.random(rng), np.array([0.02, 0.0, -0.03]))]
    for reaction, q, p_com in cases:
        expected = wrist_reading(reaction, p_com, q)
        R, p_packed = S.pack(p_com, q)
        compiled = np.full(6, np.nan)
        S._sensor_reading(tuple(reaction.tolist()), R, p_packed, compiled)
        scale = np.abs(reaction).max()
        np.testing.assert_allclose(compiled, expected, rtol=1e-12, atol=1e-12 * scale)
        np.testing.assert_allclose(np.linalg.norm(compiled[:3]), np.linalg.norm(reaction[:3]), rtol=1e-12)
    zero, at_tcp, weight, force, moment = (wrist_reading(r, p_com, q) for r, q, p_com in cases[-5:])
    assert not np.any(zero)
    np.testing.assert_allclose(at_tcp, -cases[-4][0], atol=1e-15)
    np.testing.assert_allclose(weight, [0.0, 0.0, 2.0, 0.0, 0.0, 0.0], atol=1e-15)  # a force through the TCP
    np.testing.assert_allclose(force[3:], np.cross(cases[-2][2], force[:3]), atol=1e-15)
    assert not np.any(moment[:3])
    np.testing.assert_allclose(moment[3:], -Q.matrix_from_quaternion(cases[-1][1]) @ cases[-1][0][3:], atol=1e-15)
    with pytest.raises(ValueError, match="reaction"):
        wrist_reading((1.0, 2.0), np.zeros(3), identity)
    # inside the state read, on the reactions of a world that moves: the state's wrench is the reference's
    with World(WorldConfig(tool="ring", visual_shapes=False)) as w:
        for _ in range(5):
            w.robot.command(rng.normal(size=7) * 5)
            w.step()
            state = w.robot.read()
            reaction = p.getJointState(w.robot_id, w.tool_link, physicsClientId=w.client)[2]
            np.testing.assert_allclose(state.wrench, wrist_reading(reaction, w._sensor_in_tcp_p, w._sensor_in_tcp_q),
                                       rtol=1e-12, atol=1e-12 * max(np.abs(reaction)))
            record = np.full(w._state_layout.size, np.nan)
            S._state_kernel(tuple(state.q.tolist()), tuple(state.dq.tolist()), reaction, True, w.model.joint_R,
                            w.model.joint_t, w.model.tcp_p, w.model.tcp_q, w.model.masses, w.model.coms,
                            w.model.gravity, w._sensor_R, w._sensor_in_tcp_p, record)
            for name, view in S.unpack(record, w._state_layout).items():
                np.testing.assert_array_equal(view, getattr(state, name), err_msg=name)
