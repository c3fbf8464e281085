"""``hound-train``: the paper's learning framework in MuJoCo.

    hound-train --task trot [--num-envs N] [--iterations K] [--seed S] [--out DIR] [--resume CKPT | --init-from P]
    hound-train export CKPT -o policy.pt [--onnx policy.onnx]
    hound-train export --from-bundle policy.pt --onnx policy.onnx
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time

from hound_deploy.errors import HoundError, HoundInputError


def _train_parser() -> argparse.ArgumentParser:
    from trainer.config import TASKS

    p = argparse.ArgumentParser(prog="hound-train", description="Train HOUND policies with barrier-style rewards "
                                "(subcommand: 'hound-train export CKPT -o policy.pt').")
    p.add_argument("--task", default="trot", help=f"task config: {', '.join(TASKS)} (default %(default)s)")
    p.add_argument("--num-envs", type=int, default=None, help="parallel simulations (default: the task's)")
    p.add_argument("--iterations", type=int, default=1000, help="PPO iterations (default %(default)s)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="run folder for TensorBoard logs and checkpoints (default runs/<task>)")
    start = p.add_mutually_exclusive_group()
    start.add_argument("--resume", default=None, metavar="CKPT",
                       help="continue a run from its checkpoint (same task: weights, optimiser, iteration, curriculum)")
    start.add_argument("--init-from", default=None, metavar="CKPT|BUNDLE",
                       help="warm start from a checkpoint of any task or a policy bundle (e.g. policies/trot.pt) "
                            "of the same observation/action contract: its policy weights, a fresh run otherwise")
    p.add_argument("--fidelity", default=None, metavar="TOML",
                   help="train on a fidelity file's actuator figures (hound-eval sysid's fidelity.toml: armature, "
                        "damping, friction, the drivers' gain scales and torque limits), else the robot file's")
    p.add_argument("--baseline", action="store_true", help="paper's baseline: no barrier reward, air-time reward")
    p.add_argument("--lifted-leg", choices=("RH", "LH", "RF", "LF"), default=None,
                   help="tripod: the leg held up (default LF, as in the paper's experiment)")
    p.add_argument("--save-interval", type=int, default=50, help="iterations between checkpoints")
    p.add_argument("--max-minutes", type=float, default=None, help="stop after this much training wall time")
    p.add_argument("--torch-threads", type=int, default=2,
                   help="torch threads for PPO updates (default %(default)s: the rollout's physics threads are idle "
                        "then; 1 where other work shares the cores)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _export_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hound-train export",
        description="Write a policy bundle from a checkpoint, and/or its ONNX export (the manifest in the ONNX "
                    "model's metadata, key 'hound_manifest', for other deploy stacks and --policy P.onnx).")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("checkpoint", nargs="?", help="trainer checkpoint (model_*.pt)")
    src.add_argument("--from-bundle", metavar="P.pt", help="an existing TorchScript bundle instead of a checkpoint")
    p.add_argument("-o", "--output", help="bundle path, e.g. policies/trot.pt (with a checkpoint)")
    p.add_argument("--onnx", metavar="P.onnx", help="also write the policy as ONNX")
    return p


def _export(argv: list[str]) -> int:
    from hound_deploy.bundle import load, save_onnx
    from trainer.runner import export

    p = _export_parser()
    args = p.parse_args(argv)
    if args.checkpoint and not args.output:
        p.error("a checkpoint needs -o/--output (the bundle to write)")
    if args.from_bundle and (args.output or not args.onnx):
        p.error("--from-bundle takes --onnx P.onnx (and no -o)")
    bundle_path = export(args.checkpoint, args.output) if args.checkpoint else args.from_bundle
    if args.checkpoint:
        print(f"wrote {bundle_path}")
    if args.onnx:
        print(f"wrote {save_onnx(load(bundle_path), args.onnx)}")
    return 0


def _signal_exit_code(name: str) -> int:
    """A run stopped by signal ``name`` exits 128 + its number (the shells' convention)."""
    return 128 + signal.Signals[name].value


def main(argv: list[str] | None = None) -> int:
    # OpenMP threads that spin-wait starve the physics threads on a shared 2-core machine
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv and argv[0] == "export":
            return _export(argv[1:])
        args = _train_parser().parse_args(argv)
        import torch

        from trainer.config import get_task
        from trainer.runner import STOP_SIGNALS, Runner

        torch.set_num_threads(max(1, args.torch_threads))

        if args.iterations < 1:
            raise HoundInputError(f"--iterations must be >= 1, got {args.iterations}")
        overrides = {} if args.num_envs is None else {"num_envs": args.num_envs}
        if args.fidelity:
            from sim2sim.actuator_params import ActuatorParamsError, load_params
            from hound_deploy.userfiles import read_toml

            load_params(args.fidelity)  # a bad file is one line before anything is built
            overrides["actuator_figures"] = read_toml(args.fidelity, ActuatorParamsError, "actuator params file")
        task = get_task(args.task, baseline=args.baseline, lifted_leg=args.lifted_leg, **overrides)
        runner = Runner(task, seed=args.seed, out=args.out or f"runs/{task.name}{'_baseline' if task.baseline else ''}")
        if args.resume:
            runner.resume(args.resume)
        elif args.init_from:
            print(f"hound-train: warm start from {args.init_from}: {runner.init_from(args.init_from)}")
        print(f"hound-train: {task.name}, {task.env.num_envs} envs, PPO update in {runner.ppo.precision}")
        t0 = time.time()
        it0 = runner.iteration
        runner.train(args.iterations, save_interval=args.save_interval, progress=not args.no_progress,
                     max_seconds=None if args.max_minutes is None else 60.0 * args.max_minutes)
        wall = time.time() - t0
        done = runner.iteration - it0
        steps = done * task.ppo.steps_per_env * task.env.num_envs
        latest = runner.out / "model_latest.pt"
        print(f"trained {done} iterations ({steps} env steps) in {wall:.0f} s "
              f"({steps / max(wall, 1e-9):.0f} env-steps/s); checkpoint {latest}")
        if runner.stopped_by in {s.name for s in STOP_SIGNALS}:
            print(f"hound-train: stopped by {runner.stopped_by} at iteration {runner.iteration}; "
                  f"go on with --resume {latest}", file=sys.stderr)
            return _signal_exit_code(runner.stopped_by)
        return 0
    except HoundError as e:  # TaskConfigError, CheckpointError, BundleError: one line each
        print(f"hound-train: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:  # a second signal (TrainingInterrupted), or Ctrl-C before training started
        print("hound-train: interrupted; the last saved checkpoint stands (the run folder's model_latest.pt, if any)",
              file=sys.stderr)
        return _signal_exit_code(getattr(e, "signal", "SIGINT"))


if __name__ == "__main__":
    sys.exit(main())
