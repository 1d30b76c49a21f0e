#!/usr/bin/env python3
"""MuJoCo peer of benches/fpm_step.rs (issue 15): the UniDexFPM arm + hand scene, built the way
the unidex env builds it, so that the two simulators do the same work per 30 Hz control step:

- the arm of assets/arms/ur10e.urdf as a kinematic chain (a MuJoCo model of its own with no
  contacts, used for forward kinematics and the flange Jacobian, as sim/src/arm.rs is), its base
  at (-0.8, 0, 0), solved once for the palm-down home at (0, 0, 0.3);
- one damped least-squares IK step per control step (lambda 0.05) on the 6-d flange pose delta,
  the arm and wrist joints servoed to their targets at their speed limits, the palm a mocap body
  at the flange pose x the two wrist joints (+3 cm), so it moves kinematically as unidex's does;
- the hand's 18 finger joints from assets/hands/unidex_hand.urdf (converted as in
  mujoco_peer.py) with position actuators, a 6 cm cube of 0.1 kg on the table, 120 Hz physics,
  4 physics steps per control step, an observation gathered after each control step;
- the same action pattern as fpm_step.rs (descend / rise, turn, fingers close / open, reset
  every 100 steps).

Prints control steps/s on one core and, given --unidex-steps-per-s X, the ratio unidex / MuJoCo.
Run: pip install mujoco && python3 benches/mujoco_fpm_peer.py
"""
import argparse, math, os, time, xml.etree.ElementTree as ET

import mujoco
import numpy as np

from mujoco_peer import hand_bodies, rpy_quat, scene_xml

HERE = os.path.dirname(os.path.abspath(__file__))
ARM_URDF = os.path.join(HERE, "..", "assets", "arms", "ur10e.urdf")
ARM_BASE = (-0.8, 0.0, 0.0)
HOME_PALM = np.array([0.0, 0.0, 0.3])
MOUNT = 0.03
DT = 1.0 / 30.0
PHYSICS_HZ = 120.0
SUBSTEPS = 4
WRIST_SPEED, TURN_RATE, HAND_RATE, LAMBDA = 1.0, math.pi, 20.0, 0.05
WRIST_LIMITS = [(-0.524, 0.175), (-0.698, 0.489)]
WRIST_SERVO = 2.0  # rad/s, sim/src/tasks/fpm/env.rs WRIST_SPEED


def arm_mjcf():
    """The arm as nested bodies with hinge joints and a `flange` site; returns (xml, limits,
    speeds)."""
    root = ET.parse(ARM_URDF).getroot()
    joints = {j.find("parent").get("link"): j for j in root.findall("joint")}
    limits, speeds, lines = [], [], []
    link, depth = "base_link", 0
    while link in joints:
        j = joints[link]
        o = j.find("origin")
        q = rpy_quat(*[float(v) for v in o.get("rpy").split()])
        quat = " ".join(f"{v:.9f}" for v in q)
        pad = "    " + "  " * depth
        if j.get("type") == "fixed":
            lines.append(f'{pad}<site name="flange" pos="{o.get("xyz")}" quat="{quat}"/>')
            break
        lim = j.find("limit")
        limits.append((float(lim.get("lower")), float(lim.get("upper"))))
        speeds.append(float(lim.get("velocity")))
        lines.append(f'{pad}<body name="{j.get("name")}" pos="{o.get("xyz")}" quat="{quat}">')
        lines.append(f'{pad}  <joint name="{j.get("name")}" type="hinge" axis="{j.find("axis").get("xyz")}"/>')
        lines.append(f'{pad}  <inertial pos="0 0 0" mass="1" diaginertia="0.01 0.01 0.01"/>')
        link, depth = j.find("child").get("link"), depth + 1
    for d in range(depth - 1, -1, -1):
        lines.append("    " + "  " * d + "</body>")
    base = " ".join(str(v) for v in ARM_BASE)
    xml = f"""<mujoco model="ur10e_kinematics">
  <worldbody>
   <body name="base" pos="{base}">
{chr(10).join(lines)}
   </body>
  </worldbody>
</mujoco>"""
    return xml, np.array(limits), np.array(speeds)


def scene_mjcf():
    palm, actuators = hand_bodies("0 0 0.3", 'mocap="true" quat="0.5 0.5 0.5 0.5"')
    return scene_xml("unidex_fpm_peer", palm, actuators), actuators


def quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def axis_quat(axis, angle):
    s = math.sin(angle / 2)
    return np.array([math.cos(angle / 2), axis[0] * s, axis[1] * s, axis[2] * s])


class Arm:
    """Forward kinematics and the flange Jacobian of the kinematic arm model."""

    def __init__(self):
        xml, self.limits, self.speeds = arm_mjcf()
        self.m = mujoco.MjModel.from_xml_string(xml)
        self.d = mujoco.MjData(self.m)
        self.site = self.m.site("flange").id
        self.jp, self.jr = np.zeros((3, self.m.nv)), np.zeros((3, self.m.nv))

    def flange(self, q):
        self.d.qpos[:] = q
        mujoco.mj_kinematics(self.m, self.d)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, self.d.site_xmat[self.site])
        return self.d.site_xpos[self.site].copy(), quat

    def dls_step(self, q, err):
        self.d.qpos[:] = q
        mujoco.mj_kinematics(self.m, self.d)
        mujoco.mj_comPos(self.m, self.d)
        mujoco.mj_jacSite(self.m, self.d, self.jp, self.jr, self.site)
        j = np.vstack([self.jp, self.jr])
        return j.T @ np.linalg.solve(j @ j.T + LAMBDA ** 2 * np.eye(6), err)


def pose_error(p, q, p_goal, q_goal):
    dq = quat_mul(q_goal, q * np.array([1, -1, -1, -1]))
    if dq[0] < 0:
        dq = -dq
    v = np.zeros(3)
    mujoco.mju_quat2Vel(v, dq, 1.0)
    return np.concatenate([p_goal - p, v])


def palm_down():
    # Columns: images of hand x, y, z = world y, z, x.
    m = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0]], dtype=float)
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, m.flatten())
    return q


def wrist(w):
    """Flange-to-palm offset: +mount along z, then about y, then about x."""
    q = quat_mul(axis_quat((0, 1, 0), w[0]), axis_quat((1, 0, 0), w[1]))
    return np.array([0.0, 0.0, MOUNT]), q


def palm_pose(arm, q, w):
    fp, fq = arm.flange(q)
    t, r = wrist(w)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, fq)
    return fp + rot.reshape(3, 3) @ t, quat_mul(fq, r)


def solve_home(arm):
    goal_q = palm_down()
    t, r = wrist([0.0, 0.0])
    # flange = palm * wrist^-1
    rinv = r * np.array([1, -1, -1, -1])
    fq = quat_mul(goal_q, rinv)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, fq)
    fp = HOME_PALM - rot.reshape(3, 3) @ t
    q = np.array([0.0, -1.2, 1.6, -1.97, -math.pi / 2, 0.0])
    for _ in range(400):
        p, qq = arm.flange(q)
        e = pose_error(p, qq, fp, fq)
        if np.linalg.norm(e) < 1e-9:
            break
        q = np.clip(q + arm.dls_step(q, e), arm.limits[:, 0], arm.limits[:, 1])
    return q


def euler_xyz_rotvec(a):
    q = quat_mul(quat_mul(axis_quat((1, 0, 0), a[0]), axis_quat((0, 1, 0), a[1])), axis_quat((0, 0, 1), a[2]))
    v = np.zeros(3)
    mujoco.mju_quat2Vel(v, q, 1.0)
    return v


def action(t):
    a = np.zeros(26)
    phase = t % 100
    a[2] = -0.2 if phase < 40 else 0.1
    a[5] = 0.2 if phase < 50 else -0.2
    a[8:] = 0.3 if phase < 60 else -0.5
    return a


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--unidex-steps-per-s", type=float, default=None)
    args = ap.parse_args()
    arm = Arm()
    home = solve_home(arm)
    xml, actuators = scene_mjcf()
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    lo = np.array([a[1] for a in actuators])
    hi = np.array([a[2] for a in actuators])
    tips = [m.body(n).id for n in ("fftip", "mftip", "rftip", "lftip", "thtip") if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) >= 0]
    obj = m.body("object").id
    h = 1.0 / PHYSICS_HZ

    def reset():
        mujoco.mj_resetData(m, d)
        st = {"q": home.copy(), "target": home.copy(), "w": np.zeros(2), "wt": np.zeros(2),
              "f": np.clip(np.zeros(len(actuators)), lo, hi)}
        p, q = palm_pose(arm, st["q"], st["w"])
        d.mocap_pos[0], d.mocap_quat[0] = p, q
        mujoco.mj_forward(m, d)
        return st

    st = reset()
    obs = None
    physics = 0.0
    t0 = time.perf_counter()
    for t in range(1, args.steps + 1):
        if t % 100 == 0:
            st = reset()
        a = np.clip(action(t), -1, 1)
        e = np.concatenate([a[:3] * WRIST_SPEED * DT, euler_xyz_rotvec(a[3:6] * TURN_RATE * DT)])
        st["target"] = np.clip(st["target"] + arm.dls_step(st["target"], e), arm.limits[:, 0], arm.limits[:, 1])
        for k in range(2):
            st["wt"][k] = np.clip(st["wt"][k] + a[6 + k] * HAND_RATE * DT, *WRIST_LIMITS[k])
        st["f"] = np.clip(st["f"] + a[8:8 + len(actuators)] * HAND_RATE * DT, lo, hi)
        d.ctrl[:] = st["f"]
        q0 = st["q"].copy()
        for _ in range(SUBSTEPS):
            step = arm.speeds * h
            st["q"] += np.clip(st["target"] - st["q"], -step, step)
            st["w"] += np.clip(st["wt"] - st["w"], -WRIST_SERVO * h, WRIST_SERVO * h)
            p, q = palm_pose(arm, st["q"], st["w"])
            d.mocap_pos[0], d.mocap_quat[0] = p, q
            tp = time.perf_counter()
            mujoco.mj_step(m, d)
            physics += time.perf_counter() - tp
        qd = (st["q"] - q0) / (h * SUBSTEPS)
        # The observation's ingredients (poses, joints, fingertips, object), as the env gathers them.
        obs = np.concatenate([d.mocap_pos[0], d.mocap_quat[0], st["q"], qd, d.qpos, d.qvel,
                              d.xpos[tips].ravel(), d.xquat[tips].ravel(), d.xpos[obj], d.xquat[obj]])
    dt = time.perf_counter() - t0
    sps = args.steps / dt
    print(f"mujoco {mujoco.__version__}: arm (kinematic, DLS IK) + {len(actuators)} finger actuators, "
          f"{sps:.0f} control steps/s (120 Hz physics, {SUBSTEPS} steps each; obs {obs.size} values)")
    # The C physics alone (the mj_step calls), what a C++ host around MuJoCo could at best reach.
    pps = args.steps / physics
    print(f"  of which mj_step: {100 * physics / dt:.0f}% of the time; physics alone {pps:.0f} control steps/s")
    if args.unidex_steps_per_s:
        print(f"unidex / mujoco = {args.unidex_steps_per_s / sps:.3f}; "
              f"unidex / mujoco physics alone = {args.unidex_steps_per_s / pps:.3f}")


if __name__ == "__main__":
    main()
