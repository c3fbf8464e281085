"""One lockstep episode: the deploy ``Controller`` on a ``LockstepRobot`` in simulated time.

The set-up every scenario shares: the policy bundle (loaded once per process), a ``SimClock``, the
robot at a fidelity with an optional scene (terrain, payload) or treadmill belt, a telemetry ring
sized for the run, a 1 s stand-up, and optionally the runtime's state estimator in the loop (the
full stack, as ``hound-deploy`` runs it). Scenarios add their own hooks and measures.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from hound_deploy import bundle as bundle_mod
from hound_deploy.bundle import Bundle
from hound_deploy.errors import HoundInputError
from hound_deploy.policy_runtime import RuntimeUnavailable
from hound_deploy.clock import SimClock
from hound_deploy.controller import Controller
from hound_deploy.robot import LEG_NAMES
from hound_deploy.supervisor import STAND_UP_S as SUPERVISOR_STAND_UP_S, SupervisorConfig
from hound_deploy.telemetry import TelemetryRing
from hw.config import HardwareConfig
from sim2sim import onnx_cache
from sim2sim.actuator_params import ActuatorParams
from sim2sim.batch_loop import BatchController
from sim2sim.batch_robot import RobotBatch
from sim2sim.lockstep import FAITHFUL, IDEAL, Fidelity, LockstepRobot, training_like
from sim2sim.models import EstimatorLag, LaggingEstimator
from sim2sim.terrain import Scene

FIDELITIES: dict[str, Fidelity] = {"ideal": IDEAL, "faithful": FAITHFUL}
"""The two fidelities every scenario reports; their ratio is the transfer ratio."""
REFERENCE_FIDELITIES: dict[str, Fidelity] = {f"{n}-reference": dataclasses.replace(f, drivers="python")
                                             for n, f in FIDELITIES.items()}
"""The same models with the drivers' law stepped in Python around each physics step (the reference
the drivers inside MuJoCo are tested against; slower)."""
NAMED_FIDELITIES: dict[str, Fidelity] = FIDELITIES | REFERENCE_FIDELITIES
"""Every fidelity a battery accepts by name."""
STAND_UP_S = SUPERVISOR_STAND_UP_S | {"quadruped": 1.0}
"""[s] the lockstep runs' stand-up per mode: a biped starts upright in its posture (as training's
episodes do) and is handed to its policy at once: the PD pose alone does not balance it."""


def named_fidelity(name: str, params: ActuatorParams | None = None) -> Fidelity:
    """The fidelity ``name`` (``NAMED_FIDELITIES``); ``params`` (a fidelity file's figures, e.g.
    identified by ``hound-eval sysid``) replace the robot file's in the faithful ones, the ``--fidelity
    FILE`` of every evaluation: the ideal robot stays training-like."""
    f = NAMED_FIDELITIES[name]
    return dataclasses.replace(f, params=params) if params is not None and name.startswith("faithful") else f


def fidelity_name(f: Fidelity) -> str:
    """'ideal' or 'faithful' (whatever the seed and actuator figures), else 'custom'."""
    return next((n for n, g in FIDELITIES.items() if dataclasses.replace(f, seed=g.seed, params=None) == g), "custom")


def load_bundle(policy: str | Path) -> Bundle:
    """The bundle at ``policy``, loaded once per process (and again if the file changes)."""
    p = Path(policy).resolve()
    return _load(str(p), p.stat().st_mtime_ns if p.exists() else 0)


EVAL_RUNTIME = "onnx"
"""The policy runtime evaluations use where the bundle allows it: ONNX Runtime, a third of
TorchScript's per-call time here and equal to it within ``policy_runtime.TOLERANCE``; a stateful
module keeps its TorchScript (only it reproduces its state)."""


@lru_cache(maxsize=4)
def _load(path: str, mtime_ns: int) -> Bundle:
    """On ``EVAL_RUNTIME``; a ``.pt`` bundle through its cached ONNX twin (``onnx_cache``)."""
    twin = onnx_cache.load_twin(path) if path.endswith(".pt") else None
    if twin is not None:
        return twin
    try:
        loaded = bundle_mod.load(path, runtime=EVAL_RUNTIME)
    except (RuntimeUnavailable, HoundInputError):
        return bundle_mod.load(path)
    if path.endswith(".pt"):
        onnx_cache.store_twin(loaded, path)
    return loaded


@dataclass
class Episode:
    bundle: Bundle
    clock: SimClock
    robot: LockstepRobot
    ring: TelemetryRing
    controller: Controller
    foot_geoms: np.ndarray  # MuJoCo geom ids of the feet, LEG_NAMES order

    def elapsed(self) -> float:
        """Seconds since the controller's first tick."""
        return self.clock.now() - self.controller.t0

    def telemetry(self) -> dict:
        """Every tick so far: (n, width) arrays, ``hound_deploy.telemetry.FIELDS``."""
        return self.ring.latest(self.ring.written)


@functools.cache
def physics_dt() -> float:
    """The simulator's physics step [s] (the robot file's ``timestep``)."""
    from hound_deploy import robot

    return float(robot.load_mujoco(scene=False).opt.timestep)


def episode_fidelity(b: Bundle, fidelity: Fidelity, seed: int | None = None) -> Fidelity:
    """The fidelity a run of bundle ``b`` gets: the ideal ones take the bundle's trained action
    latency (``training_like``); ``seed`` replaces the fidelity's (noise, jitter, drops)."""
    if fidelity in (IDEAL, REFERENCE_FIDELITIES["ideal-reference"]):  # equal, not only the same object: pickled tasks
        fidelity = dataclasses.replace(training_like(b.manifest, physics_dt()), drivers=fidelity.drivers)
    return fidelity if seed is None else dataclasses.replace(fidelity, seed=seed)


def bundle_mode(b: Bundle) -> str:
    """The locomotion mode bundle ``b`` was trained in (a bundle without a training contract: quadruped)."""
    return b.manifest.training.mode if b.manifest.training is not None else "quadruped"


def make_batch(policy: str | Path, n: int, fidelity: Fidelity | Sequence[Fidelity] = IDEAL,
               seeds: Sequence[int] | None = None, *, scene: Scene | None = None, nthread: int = 0) -> BatchController:
    """``make_episode``'s batched twin: n robots at ``fidelity`` (one for all or one per robot, each
    as ``episode_fidelity`` makes it; ``seeds``, one per robot, seed each robot's own draws, as
    ``make_episode``'s seed its robot's; None: each robot's fidelity's seed) on ``scene``, the
    bundle's mode and stand-up, on the batched loop; the controller holds its ``robots`` and
    ``bundle``. ``nthread``: MuJoCo's threads (0: every CPU)."""
    b = load_bundle(policy)
    f = episode_fidelity(b, fidelity) if isinstance(fidelity, Fidelity) else [episode_fidelity(b, x) for x in fidelity]
    mode = bundle_mode(b)
    robots = RobotBatch(n, b.manifest.control_period, f, seeds, scene=scene, stance=mode, nthread=nthread)
    return BatchController(robots, b, SimClock(), SupervisorConfig(stand_up_time=STAND_UP_S[mode]))


def make_episode(policy: str | Path, duration: float, fidelity: Fidelity = IDEAL, *, seed: int | None = None,
                 scene: Scene | None = None, belt_length: float = 0.0, estimator: bool = False,
                 config: HardwareConfig | None = None, estimator_lag: EstimatorLag | None = None) -> Episode:
    """Everything for one run of up to ``duration`` [s]; ``seed`` replaces the fidelity's (noise,
    jitter, drops); ``estimator``: the deploy loop's default state estimator runs in the loop;
    ``config``: the hardware config (default the shipped one; its miss budgets judge ``Fidelity.replies``);
    ``estimator_lag``: the estimator falls behind as its process does on a loaded host."""
    b = load_bundle(policy)
    fidelity = episode_fidelity(b, fidelity, seed)
    clock = SimClock()
    mode = bundle_mode(b)
    robot_if = LockstepRobot(clock, b.manifest.control_period, config=config, fidelity=fidelity,
                             belt_length=belt_length, scene=scene, stance=mode)
    ring = TelemetryRing(capacity=int(duration / b.manifest.control_period) + 200)
    est = None
    if estimator:
        from hound_deploy.estimation import default_estimator

        est = default_estimator()
        if estimator_lag is not None:
            est = LaggingEstimator(est, estimator_lag, seed=fidelity.seed + 5)
    c = Controller(robot_if, b, clock, estimator=est, truth=robot_if.truth, telemetry=ring,
                   supervisor_config=SupervisorConfig(stand_up_time=STAND_UP_S[mode]))
    m = robot_if.physics.model
    return Episode(b, clock, robot_if, ring, c, np.array([m.geom(f"{leg}_foot_geom").id for leg in LEG_NAMES]))


FALL_HEIGHT = 0.25  # m: trunk this close to its feet is a fall (the nominal stance is ~0.55 m)


def fall_reason(ep: Episode) -> str | None:
    """Why the episode counts as fallen, or None: a latched supervisor fault (tilt, joint limits, ...)
    or the trunk within ``FALL_HEIGHT`` of its mean foot height (works on any terrain)."""
    sup = ep.controller.supervisor
    if sup.latched:
        return f"fault: {sup.faults[0]['reason']}" if sup.faults else "fault"
    ph = ep.robot.physics
    feet = ph.data.geom_xpos[ep.foot_geoms, 2]
    if ph.data.qpos[2] - feet.mean() < FALL_HEIGHT:
        return "fell"
    return None

