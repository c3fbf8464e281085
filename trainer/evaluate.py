"""Quick faithful check of a policy bundle in plain MuJoCo: 1 kHz physics, explicit joint PD, one tick latency.

Nothing from the training env is used: the robot file's motors get τ = kp (q* − q) − kd q̇ (manifest
gains, clamped to the motors' ctrlrange) at every 1 ms step; every 10 ms the loop reads the state,
builds the observation with ``ObservationBuilder`` / ``GaitClock`` (foot positions from body-frame
site positions), runs the bundle, and the new targets apply from the next tick on (~10 ms latency).

    python -m trainer.evaluate policies/trot.pt [--speeds 0 0.5 1.0] [--seconds 20]
"""

from __future__ import annotations

import argparse
import json

import mujoco
import numpy as np

from hound_deploy import bundle as bundle_mod
from hound_deploy import robot
from hound_deploy.gait import GaitClock
from hound_deploy.observation import ObservationBuilder, raw_inputs


def run_episode(bundle, command, seconds: float = 20.0, ramp_s: float = 1.0, physics_dt: float = 0.001,
                latency_ticks: int = 1, seed: int = 0) -> dict:
    """Run one episode at a fixed command (vx, vy, wz) ramped over ``ramp_s``; return metrics."""
    man = bundle.manifest
    model = robot.load_mujoco()
    model.opt.timestep = physics_dt
    data = mujoco.MjData(model)
    data.qpos[:] = robot.NOMINAL_QPOS
    data.qpos[2] = 0.58
    mujoco.mj_forward(model, data)
    iq, iv, ia = robot.qpos_indices(model), robot.dof_indices(model), robot.actuator_indices(model)
    lim = model.actuator_ctrlrange[ia, 1]
    sites = [model.site(s).id for s in robot.FOOT_SITES]
    foot_geoms = [model.geom(f"{leg}_foot_geom").id for leg in robot.LEG_NAMES]
    allowed = set(foot_geoms) | {model.geom(f"{leg}_calf_geom").id for leg in robot.LEG_NAMES}
    floor = model.geom("floor").id
    trunk = model.body("trunk").id
    builder = ObservationBuilder(man.observation_terms, 1)
    clock = GaitClock(man.gait, 1)
    substeps = int(round(man.control_period / physics_dt))
    target = robot.NOMINAL_QPOS[7:].copy()
    pending = [target.copy() for _ in range(latency_ticks)]
    prev_action = np.zeros(12)
    q_target_prev = target.copy()
    command = np.asarray(command, dtype=float)
    ticks = int(round(seconds / man.control_period))
    vx_log, t_log, agree, fell = [], [], [], None
    for k in range(ticks):
        t = k * man.control_period
        cmd = command * min(1.0, t / ramp_s) if ramp_s > 0 else command
        # --- read state, observe, act (the action applies latency_ticks later) ---
        rot = data.xmat[trunk].reshape(3, 3)
        feet = (data.site_xpos[sites] - data.xpos[trunk]) @ rot
        gstate = clock.state(cmd[None])
        obs = builder.build(raw_inputs(
            quat_wxyz=data.qpos[3:7][None], gyro=data.qvel[3:6][None], q=data.qpos[iq][None], dq=data.qvel[iv][None],
            q_target_prev=q_target_prev[None], foot_pos_body=feet[None], prev_action=prev_action[None], command=cmd[None],
            cyclic=gstate.cyclic, stand=gstate.stand, nominal_pose=man.default_pose))
        action = bundle.act(obs)[0]
        prev_action = action
        new_target = man.joint_targets(action[None])[0]
        q_target_prev = new_target
        pending.append(new_target)
        target = pending.pop(0)
        # --- 10 ms of 1 kHz physics with explicit PD ---
        for _ in range(substeps):
            q, dq = data.qpos[iq], data.qvel[iv]
            data.ctrl[ia] = np.clip(man.kp * (target - q) - man.kd * dq, -lim, lim)
            mujoco.mj_step(model, data)
        clock.step(man.control_period, cmd[None])
        # --- measure ---
        contact = np.zeros(4, dtype=bool)
        bad = False
        for c in data.contact[:data.ncon]:
            for g in (c.geom1, c.geom2):
                if g in foot_geoms:
                    contact[foot_geoms.index(g)] = True
                elif g != floor and g not in allowed:
                    bad = True
        rot = data.xmat[trunk].reshape(3, 3)
        v_body = rot.T @ data.qvel[0:3]
        if bad or rot[2, 2] < 0.5:
            fell = t
            break
        st = clock.state(cmd[None])
        if not st.stand[0]:
            g = st.g[0]
            firm = np.abs(g) >= -man.gait.gait_bound  # outside the flexible margin
            agree.extend((contact[firm] == (g[firm] > 0)).tolist())
        vx_log.append(v_body[0])
        t_log.append(t)
    t_arr, vx = np.array(t_log), np.array(vx_log)
    steady = t_arr >= ramp_s + 1.0
    rmse = float(np.sqrt(np.mean((vx[steady] - command[0]) ** 2))) if steady.any() else float("nan")
    return {"command": command.tolist(), "survived_s": seconds if fell is None else fell, "fell": fell is not None,
            "vx_rmse": rmse, "vx_mean": float(vx[steady].mean()) if steady.any() else float("nan"),
            "contact_agreement": float(np.mean(agree)) if agree else float("nan")}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("bundle")
    p.add_argument("--speeds", type=float, nargs="+", default=[0.0, 0.5, 1.0])
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--extra", action="store_true", help="also lateral and turning commands")
    args = p.parse_args(argv)
    b = bundle_mod.load(args.bundle)
    cmds = [(v, 0.0, 0.0) for v in args.speeds]
    if args.extra:
        cmds += [(0.0, 0.3, 0.0), (0.5, 0.0, 0.5), (-0.5, 0.0, 0.0)]
    for c in cmds:
        print(json.dumps(run_episode(b, c, args.seconds)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
