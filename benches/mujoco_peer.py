#!/usr/bin/env python3
"""MuJoCo peer of benches/sim_step.rs: the same hand (from assets/hands/unidex_hand.urdf,
converted here to MJCF: capsule/box geoms, hinge joints with position actuators, a free
root driven by 6 force/torque motors, no hand gravity), a 6 cm cube on a table, 120 Hz
physics and 2 physics steps per 60 Hz control step, the same open/close action pattern.

Prints control steps/s on one core and, given --unidex-steps-per-s X, the ratio.
Run: pip install mujoco && python3 benches/mujoco_peer.py
"""
import argparse, math, os, time, xml.etree.ElementTree as ET

import mujoco

HERE = os.path.dirname(os.path.abspath(__file__))
URDF = os.path.join(HERE, "..", "assets", "hands", "unidex_hand.urdf")


def rpy_quat(r, p, y):
    cr, sr, cp, sp, cy, sy = math.cos(r / 2), math.sin(r / 2), math.cos(p / 2), math.sin(p / 2), math.cos(y / 2), math.sin(y / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def hand_bodies(pos, attrs="", indent="    "):
    """The hand of assets/hands/unidex_hand.urdf as MJCF bodies: the palm at `pos` with the extra
    body attributes `attrs`, its fingers as hinge joints; returns (lines, [(joint, lower, upper,
    effort)] of every revolute joint)."""
    root = ET.parse(URDF).getroot()
    links = {l.get("name"): l for l in root.findall("link")}
    joints = root.findall("joint")
    children = {}
    for j in joints:
        children.setdefault(j.find("parent").get("link"), []).append(j)
    actuators = []

    def body_xml(link_name, pos="0 0 0", joint=None, indent="    "):
        l = links[link_name]
        out = [f'{indent}<body name="{link_name}" pos="{pos}">']
        if joint is not None and joint.get("type") == "revolute":
            lim = joint.find("limit")
            axis = joint.find("axis").get("xyz")
            out.append(f'{indent}  <joint name="{joint.get("name")}" type="hinge" axis="{axis}" range="{lim.get("lower")} {lim.get("upper")}" damping="0.1"/>')
            actuators.append((joint.get("name"), float(lim.get("lower")), float(lim.get("upper")), float(lim.get("effort"))))
        inertial = l.find("inertial")
        if inertial is not None:
            m = float(inertial.find("mass").get("value"))
            if m > 0:
                ipos = inertial.find("origin").get("xyz")
                i = inertial.find("inertia")
                out.append(f'{indent}  <inertial pos="{ipos}" mass="{m}" diaginertia="{max(float(i.get("ixx")),1e-8)} {max(float(i.get("iyy")),1e-8)} {max(float(i.get("izz")),1e-8)}"/>')
        for c in l.findall("collision"):
            o = c.find("origin")
            xyz = o.get("xyz")
            q = rpy_quat(*[float(v) for v in o.get("rpy").split()])
            g = c.find("geometry")[0]
            quat = " ".join(f"{v:.6f}" for v in q)
            if g.tag == "capsule":
                out.append(f'{indent}  <geom type="capsule" size="{g.get("radius")} {float(g.get("length"))/2}" pos="{xyz}" quat="{quat}" contype="1" conaffinity="2" friction="1"/>')
            elif g.tag == "box":
                s = " ".join(str(float(v) / 2) for v in g.get("size").split())
                out.append(f'{indent}  <geom type="box" size="{s}" pos="{xyz}" quat="{quat}" contype="1" conaffinity="2" friction="1"/>')
        for j in children.get(link_name, []):
            c = j.find("child").get("link")
            jp = j.find("origin").get("xyz")
            out.extend(body_xml(c, jp, j if j.get("type") == "revolute" else None, indent + "  "))
        out.append(f"{indent}</body>")
        return out

    lines = body_xml("palm", pos, None, indent)
    lines[0] = lines[0].replace(">", f" {attrs}>", 1) if attrs else lines[0]
    return lines, actuators


def build_mjcf():
    # Palm-down pose: hand x,y,z -> world y,z,x.
    palm, actuators = hand_bodies("-0.09 0 0.12", 'quat="0.5 0.5 0.5 0.5" gravcomp="1"')
    palm.insert(1, '      <freejoint name="root"/>')
    return scene_xml("unidex_peer", palm, actuators), actuators


def scene_xml(model, palm, actuators):
    """The peers' MJCF: 120 Hz physics, the table, a 6 cm cube of 0.1 kg, the hand bodies `palm`
    and a position actuator (kp 3, the hand's effort limits) on every revolute joint in
    `actuators`."""
    acts = [
        f'    <position name="a_{n}" joint="{n}" kp="3" ctrlrange="{lo} {hi}" forcerange="{-e} {e}" forcelimited="true"/>'
        for (n, lo, hi, e) in actuators
    ]
    return f"""<mujoco model="{model}">
  <option timestep="{1 / 120}" gravity="0 0 -9.81" integrator="implicitfast"/>
  <worldbody>
    <geom name="table" type="box" size="0.6 0.6 0.05" pos="0 0 -0.05" contype="2" conaffinity="3" friction="1"/>
    <body name="object" pos="0 0 0.03"><freejoint/><geom type="box" size="0.03 0.03 0.03" mass="0.1" contype="2" conaffinity="3" friction="1"/></body>
{chr(10).join(palm)}
  </worldbody>
  <actuator>
{chr(10).join(acts)}
  </actuator>
</mujoco>"""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--unidex-steps-per-s", type=float, default=None)
    args = ap.parse_args()
    xml, actuators = build_mjcf()
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    palm = m.body("palm").id
    n_act = len(actuators)
    t0 = time.perf_counter()
    for t in range(args.steps):
        closing = (t % 200) >= 60
        for k, (_, lo, hi, _) in enumerate(actuators):
            a = 0.6 if closing else -1.0
            d.ctrl[k] = lo + 0.5 * (a + 1) * (hi - lo)
        d.xfrc_applied[palm, :3] = [0, 0, (0.2 if closing else -0.5) * 12.0]
        for _ in range(2):
            mujoco.mj_step(m, d)
        if t % 200 == 199:
            mujoco.mj_resetData(m, d)
    dt = time.perf_counter() - t0
    sps = args.steps / dt
    print(f"mujoco {mujoco.__version__}: {n_act} finger actuators + 6 root, {sps:.0f} control steps/s (120 Hz physics, 2 steps each)")
    if args.unidex_steps_per_s:
        print(f"unidex / mujoco = {args.unidex_steps_per_s / sps:.3f}")


if __name__ == "__main__":
    main()
