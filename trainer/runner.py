"""Training loop: rollouts on the batched env, multi-critic PPO, TensorBoard, checkpoints, export."""

from __future__ import annotations

import contextlib
import json
import math
import signal
import subprocess
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from hound_deploy.errors import HoundInputError
from trainer.actor_critic import ActorCritic, ExportedPolicy
from trainer.config import TaskConfigError, TaskConfig, get_task
from trainer.env import PRIVILEGED, HoundEnv
from trainer.ppo import PPO
from trainer.storage import RolloutStorage

CHECKPOINT_FORMAT = "hound-trainer-checkpoint-1"


BUNDLE_NORMALIZER_COUNT = 1e6
"""Samples the observation normaliser of a warm start from a bundle counts as seen, where the
bundle does not record its env steps (the running statistics then move slowly, as trained)."""


class CheckpointError(HoundInputError):
    """A checkpoint is unreadable or does not fit the requested task."""


def _is_bundle(path: Path) -> bool:
    """A TorchScript bundle (a zip with the manifest extra file) rather than a trainer checkpoint."""
    import zipfile

    try:
        with zipfile.ZipFile(path) as z:
            return any(n.endswith("extra/manifest.json") for n in z.namelist())
    except (OSError, zipfile.BadZipFile):
        return False


def git_commit() -> str | None:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], cwd=Path(__file__).resolve().parent, capture_output=True,
                              text=True, check=True, timeout=5).stdout.strip() or None
    except Exception:
        return None


def make_actor_critic(task: TaskConfig, obs_size: int, priv_size: int, num_actions: int = 12) -> ActorCritic:
    p = task.ppo
    return ActorCritic(obs_size, priv_size, num_actions, task.critics, p.actor_hidden, p.critic_hidden,
                       p.estimator_hidden, p.init_noise_std)


def load_checkpoint(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        ck = torch.load(str(path), map_location="cpu", weights_only=True)
    except Exception as e:
        raise CheckpointError(f"{path}: not a trainer checkpoint ({str(e).splitlines()[0][:120]})") from None
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: not a hound-train checkpoint (format {ck.get('format') if isinstance(ck, dict) else None!r})")
    return ck


class Runner:
    def __init__(self, task: TaskConfig, seed: int = 0, out: str | Path = "runs/trot", log: bool = True) -> None:
        self.task, self.seed, self.out = task, seed, Path(out)
        torch.manual_seed(seed)
        np.random.seed(seed)
        self.env = HoundEnv(task, seed=seed)
        self.ac = make_actor_critic(task, self.env.obs_size, self.env.priv_size)
        self.ppo = PPO(self.ac, task.ppo)
        self.iteration = 0
        self.total_steps = 0
        self.writer = None
        if log:
            from torch.utils.tensorboard import SummaryWriter

            self.out.mkdir(parents=True, exist_ok=True)
            self.writer = SummaryWriter(str(self.out))
            (self.out / "config.json").write_text(json.dumps(task.to_dict(), indent=1, default=str))
        self.history: list[dict] = []

    # --- checkpoints ----------------------------------------------------------------------------
    def state(self) -> dict:
        return {"format": CHECKPOINT_FORMAT, "task": self.task.name, "baseline": self.task.baseline,
                "config_hash": self.task.config_hash(), "config_json": json.dumps(self.task.to_dict(), default=str),
                "seed": self.seed, "iteration": self.iteration, "total_steps": self.total_steps,
                "model": self.ac.state_dict(), "optimizer": self.ppo.optimizer.state_dict(), "lr": self.ppo.lr,
                "obs_size": self.env.obs_size, "git_commit": git_commit(),
                "curriculum": self.env.curriculum_state()}

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        torch.save(self.state(), str(tmp))
        tmp.replace(path)
        return path

    def resume(self, path: str | Path) -> None:
        ck = load_checkpoint(path)
        if ck["task"] != self.task.name or bool(ck["baseline"]) != self.task.baseline:
            raise CheckpointError(f"{path}: checkpoint is for task {ck['task']!r}{' (baseline)' if ck['baseline'] else ''}, "
                                  f"not {self.task.name!r}{' (baseline)' if self.task.baseline else ''}")
        if ck["obs_size"] != self.env.obs_size:
            raise CheckpointError(f"{path}: checkpoint observation size {ck['obs_size']} != task's {self.env.obs_size}")
        self.ac.load_state_dict(ck["model"])
        self.ppo.optimizer.load_state_dict(ck["optimizer"])
        self.ppo.lr = float(ck["lr"])
        self.iteration, self.total_steps = int(ck["iteration"]), int(ck["total_steps"])
        if ck.get("curriculum"):
            self.env.load_curriculum_state(ck["curriculum"])

    def init_from(self, path: str | Path) -> str:
        """Warm start: the policy's weights from a checkpoint (any task of the same observation and
        action contract: actor, estimator, σ, normalisers, and the critics of the same names) or a
        policy bundle (actor, estimator, observation normaliser; the critics start fresh). The
        optimiser, iteration count and curriculum start fresh. Returns what was loaded, in words."""
        path = Path(path)
        if path.suffix == ".pt" and _is_bundle(path):
            return self._init_from_bundle(path)
        ck = load_checkpoint(path)
        if ck["obs_size"] != self.env.obs_size:
            raise CheckpointError(f"{path}: checkpoint observation size {ck['obs_size']} != task's {self.env.obs_size}")
        trained = json.loads(ck["config_json"])
        self._check_contract(path, trained["observation_terms"], trained["env"]["action_scale"])
        own = self.ac.state_dict()
        take = {k: v for k, v in ck["model"].items() if k in own and own[k].shape == v.shape}
        self.ac.load_state_dict(take, strict=False)
        fresh = sorted({k.split(".")[1] for k in own if k.startswith("critics.") and k not in take})
        return (f"policy, estimator and normalisers of {ck['task']!r} iteration {ck['iteration']}"
                + (f"; critics {fresh} fresh" if fresh else "; critics too"))

    def _init_from_bundle(self, path: Path) -> str:
        from hound_deploy.bundle import load

        bundle = load(path)
        m = bundle.manifest
        self._check_contract(path, [t.to_dict() for t in m.observation_terms], m.action_scale)
        try:
            state = {k: v.detach().clone() for k, v in bundle.module.state_dict().items()}
            mean, std = state.pop("mean"), state.pop("std")
            weights = {k: v for k, v in state.items() if k.startswith(("actor.", "estimator."))}
            own = self.ac.state_dict()
            if set(weights) != {k for k in own if k.startswith(("actor.", "estimator."))} or \
                    any(own[k].shape != v.shape for k, v in weights.items()):
                raise KeyError("its actor/estimator layers differ from the task's")
        except (KeyError, AttributeError, RuntimeError) as e:
            raise CheckpointError(f"{path}: not a hound-train policy bundle to start from ({e})") from None
        self.ac.load_state_dict(weights, strict=False)
        with torch.no_grad():
            norm = self.ac.obs_norm
            norm.mean.copy_(mean)
            norm.var.copy_(std ** 2 - norm.eps)
            norm.count.fill_(float(m.provenance.get("env_steps") or BUNDLE_NORMALIZER_COUNT))
        return f"actor, estimator and observation normaliser of bundle {path.name}; critics fresh"

    def _check_contract(self, path: Path, terms: list[dict], action_scale: float) -> None:
        own = [t.to_dict() for t in self.task.observation_terms]
        if terms != own:
            names = lambda ts: [(t["name"], t["size"], t.get("history", 1)) for t in ts]
            raise CheckpointError(f"{path}: its observation terms {names(terms)} differ from the task's {names(own)}")
        if not math.isclose(float(action_scale), self.task.env.action_scale):
            raise CheckpointError(f"{path}: action scale {action_scale} != the task's {self.task.env.action_scale}")

    # --- training -------------------------------------------------------------------------------
    def train(self, iterations: int, save_interval: int = 50, progress: bool = True,
              max_seconds: float | None = None) -> list[dict]:
        """Run ``iterations`` PPO iterations (or stop after ``max_seconds`` of wall time, or at the
        end of the iteration in progress on SIGINT / SIGTERM: ``self.stopped_by`` says which; the
        checkpoint saved is then that iteration's, whole). A second signal raises
        ``TrainingInterrupted`` at once (the last saved checkpoint stands: saves are atomic)."""
        from tqdm import tqdm

        task, env, ac, p = self.task, self.env, self.ac, self.task.ppo
        T, N = p.steps_per_env, env.num_envs
        storage = RolloutStorage(T, N, env.obs_size, env.priv_size, env.num_actions, task.critics)
        timeouts = torch.zeros(T, N)
        obs = torch.from_numpy(env.reset_all().copy())
        priv = torch.from_numpy(env.privileged())
        bar = tqdm(range(iterations), disable=not progress, desc=f"hound-train {task.name}", dynamic_ncols=True)
        t_start = time.perf_counter()
        self.stopped_by = "iterations"
        with _stop_requests() as stop:
            for _ in bar:
                t0 = time.perf_counter()
                if stop:  # (its name is taken below)
                    break
                if max_seconds is not None and t0 - t_start > max_seconds:
                    self.stopped_by = "max_seconds"
                    break
                logs: dict[str, list[float]] = {}
                with torch.no_grad():
                    for t in range(T):
                        with self.ppo.autocast():  # exploration only: the update recomputes the old policy
                            dist = ac.distribution(obs)
                        actions = dist.sample()
                        next_obs, info = env.step(actions.numpy())
                        rewards = {k: torch.from_numpy(info.rewards[k]).float() for k in task.critics}
                        storage.add(obs, priv, actions, dist.log_prob(actions).sum(-1), dist.mean, dist.stddev,
                                    {k: torch.zeros(N) for k in task.critics}, rewards, torch.from_numpy(info.done).float())
                        timeouts[t] = torch.from_numpy(info.timeout).float()
                        for k, v in info.log.items():
                            logs.setdefault(k, []).append(v)
                        obs = torch.from_numpy(next_obs.copy())
                        priv = torch.from_numpy(env.privileged())
                    t_roll = time.perf_counter() - t0
                    # normalisers follow the data; old policy outputs and values are recomputed with them
                    flat_obs, flat_priv = storage.obs.reshape(T * N, -1), storage.priv.reshape(T * N, -1)
                    ac.update_normalizers(flat_obs, flat_priv)
                    with self.ppo.autocast():
                        dist = ac.distribution(flat_obs)
                        vals = ac.values(flat_obs, flat_priv)
                        last = ac.values(obs, priv)
                    storage.mu[:] = dist.mean.reshape(T, N, -1)
                    storage.sigma[:] = dist.stddev.reshape(T, N, -1)
                    storage.log_prob[:] = dist.log_prob(storage.actions.reshape(T * N, -1)).sum(-1).reshape(T, N)
                    for k in task.critics:
                        storage.values[k][:] = vals[k].reshape(T, N)
                        storage.rewards[k] += p.gamma * storage.values[k] * timeouts  # bootstrap time-outs
                    storage.compute_returns(last, p.gamma, p.lam)
                stats = self.ppo.update(storage)
                t_total = time.perf_counter() - t0
                self.iteration += 1
                self.total_steps += T * N
                rec = {k: float(np.nanmean(v)) if np.isfinite(v).any() else math.nan for k, v in logs.items()}
                rec.update(stats)
                for k in task.critics:
                    rec[f"value/{k}"] = float(storage.values[k].mean())
                    rec[f"return/{k}_step_mean"] = float(storage.rewards[k].mean())
                rec["perf/env_steps_per_s"] = T * N / t_roll
                rec["perf/total_steps_per_s"] = T * N / t_total
                rec["perf/update_s"] = t_total - t_roll
                rec["iteration"] = self.iteration
                self.history.append(rec)
                if self.writer is not None:
                    for k, v in rec.items():
                        if k != "iteration" and np.isfinite(v):
                            self.writer.add_scalar(k, v, self.iteration)
                bar.set_postfix(ret=f"{rec.get('episode_return_standard', math.nan):.1f}",
                                vx_err=f"{rec['tracking/vx_abs_err']:.2f}", sps=f"{rec['perf/total_steps_per_s']:.0f}")
                if self.writer is not None and (self.iteration % save_interval == 0):
                    self.save(self.out / f"model_{self.iteration}.pt")
                    self.save(self.out / "model_latest.pt")
            if stop:  # (also one that came during the last iteration)
                self.stopped_by = stop[0]
            if self.writer is not None:  # under the handlers still: a second signal here leaves the last save
                self.save(self.out / "model_latest.pt")
                self.writer.flush()
        return self.history


# --- export -------------------------------------------------------------------------------------
def training_contract(trained: dict, curriculum: dict | None = None):
    """What a run assumed about the robot (``TrainingContract``), from its task config as saved in
    the checkpoint (``TaskConfig.to_dict``) and the hardware config its env was built from; with a
    speed curriculum, the forward range is the one it reached (``curriculum["vx_max"]``)."""
    from hound_deploy import robot
    from hound_deploy.supervisor import SupervisorConfig
    from hound_deploy.training_contract import NOMINAL_ORIENTATION, TrainingContract
    from hw.config import load_config

    env, tr, sup = trained["env"], load_config().transmission, SupervisorConfig()
    substeps = env["latency_substeps"]
    ranges = {a: tuple(env["commands"][a]) for a in ("vx", "vy", "wz")}
    if curriculum and curriculum.get("vx_max") is not None:
        ranges["vx"] = (ranges["vx"][0], min(ranges["vx"][1], float(curriculum["vx_max"])))
    return TrainingContract(
        command_ranges=ranges,
        coupling=tuple(tuple(r) for r in tr.coupling), sign=tuple(tr.sign),
        action_latency_s=(substeps[0] * env["physics_dt"], substeps[1] * env["physics_dt"]),
        max_target_rate=sup.max_target_rate, target_margin=sup.target_margin, contact_force_n=robot.CONTACT_FORCE_N,
        mode=trained["mode"], nominal_orientation=NOMINAL_ORIENTATION[trained["mode"]],
        barriers=trained_bounds(trained),
        joint_reading_age_s=tuple(a * env["physics_dt"] * env["decimation"] for a in env.get("reading_age_ticks", (0, 0))))


def trained_bounds(trained: dict):
    """The constraint bounds a run kept (``ConstraintBounds`` rows), from its saved task config:
    each barrier row with the gait's own lower bounds filled in (``config.GAIT_BOUNDS``)."""
    from hound_deploy.constraints import ConstraintBounds
    from trainer.config import GAIT_BOUNDS

    rows = []
    for b in trained["barriers"]:
        lower = trained["gait"][GAIT_BOUNDS[b["name"]]] if b["name"] in GAIT_BOUNDS else b["lower"]
        rows.append(ConstraintBounds.from_dict({"name": b["name"], "lower": lower, "upper": b["upper"],
                                                "fast": b.get("fast")}))
    return tuple(rows)


def export(checkpoint: str | Path, output: str | Path) -> Path:
    """Write a policy bundle (TorchScript + manifest) from a trainer checkpoint."""
    from hound_deploy.bundle import save
    from hound_deploy.stand import DEFAULT_KD, DEFAULT_KP, stand_manifest

    ck = load_checkpoint(checkpoint)
    try:
        task = get_task(ck["task"], baseline=bool(ck["baseline"]))
    except TaskConfigError as e:
        raise CheckpointError(f"{checkpoint}: {e}") from None
    from trainer.env import PRIVILEGED_SIZE

    # the gait and observation terms the policy was trained with (presets may have changed since)
    from hound_deploy.gait import GaitSpec
    from hound_deploy.observation import ObsTerm

    trained = json.loads(ck["config_json"])
    try:
        gait = GaitSpec.from_dict(trained["gait"])
        terms = tuple(ObsTerm.from_dict(t) for t in trained["observation_terms"])
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"{checkpoint}: checkpoint config has no valid gait/observation terms ({e})") from None
    task = replace(task, gait=gait, observation_terms=terms)
    try:
        training = training_contract(trained, ck.get("curriculum"))
    except (KeyError, TypeError, ValueError) as e:
        raise CheckpointError(f"{checkpoint}: checkpoint config does not say what training assumed ({e})") from None
    obs_size = int(ck["obs_size"])
    ac = make_actor_critic(task, obs_size, PRIVILEGED_SIZE)
    ac.load_state_dict(ck["model"])
    module = ExportedPolicy(ac, task.env.action_clip).eval()
    from hound_deploy import robot

    manifest = stand_manifest(
        default_pose=robot.NOMINAL_POSES[trained["mode"]].copy(),
        gait=task.gait, observation_terms=task.observation_terms, action_scale=task.env.action_scale,
        action_clip=task.env.action_clip, kp=DEFAULT_KP.copy(), kd=DEFAULT_KD.copy(), control_period=task.env.physics_dt * task.env.decimation,
        normalizer="baked", estimator_outputs=tuple({"name": n, "size": s} for n, s in PRIVILEGED), training=training,
        provenance={"tool": "hound-train", "task": task.name, "baseline": task.baseline,
                    "git_commit": ck.get("git_commit"), "config_hash": ck["config_hash"], "seed": ck["seed"],
                    "iteration": ck["iteration"], "env_steps": ck["total_steps"],
                    "actuator_figures": trained["env"].get("actuator_figures"),
                    "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")},
    )
    if manifest.observation_size != obs_size:
        raise CheckpointError(f"{checkpoint}: observation size {obs_size} != manifest's {manifest.observation_size}")
    return save(module, manifest, output)


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""The signals that stop training after the iteration in progress (a second one: at once)."""


class TrainingInterrupted(KeyboardInterrupt):
    """A second SIGINT / SIGTERM during training: stop at once (``signal``: its name)."""

    def __init__(self, signal_name: str) -> None:
        super().__init__(signal_name)
        self.signal = signal_name


@contextlib.contextmanager
def _stop_requests():
    """A list that gets the signal's name on the first SIGINT / SIGTERM (training stops after the
    iteration in progress); a second one raises ``TrainingInterrupted``. Off the main thread (where
    no handler can be set): a list that stays empty."""
    requests: list[str] = []
    if threading.current_thread() is not threading.main_thread():
        yield requests
        return

    def handler(signum, frame):
        name = signal.Signals(signum).name
        if requests:
            raise TrainingInterrupted(name)
        requests.append(name)

    previous = {s: signal.signal(s, handler) for s in STOP_SIGNALS}
    try:
        yield requests
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
