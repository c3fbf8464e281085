"""Benchmark: ``hound-eval scorecard`` on this tree against an earlier tree of this repository,
alternating in one sitting (issue 18's acceptance: under a quarter of the time it took when filed).

    python benchmarks/bench_scorecard.py                       # policies/trot.pt, against BASELINE, 3 rounds
    python benchmarks/bench_scorecard.py --baseline REF --rounds 5 --policy P

The earlier tree is checked out (``git worktree``, detached, removed after) and run from its own
directory on this tree's virtual environment, the same policy file and the same default options;
each round runs it, then this tree. Every run is a fresh process (imports, pool start-up, the
figures, the report), timed from start to exit. Printed: each run's wall time, each round's ratio
(this tree / the earlier one) and their median, with the host's CPU model and how much of its CPUs
it gets (``host.describe``) before and after: other tenants come and go within minutes, which is
why the two alternate.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from host import describe  # noqa: E402  (benchmarks/host.py, beside this script)

ROOT = Path(__file__).resolve().parent.parent
BASELINE = "5d59fef"
"""The tree issue 18 was filed against (its last commit before the issue's work began)."""
RUN = "import sys; from sim2sim.cli import main; sys.exit(main(sys.argv[1:]))"


def scorecard_s(tree: Path, policy: Path, out: Path) -> float:
    """Wall seconds of one ``hound-eval scorecard`` of ``policy`` from ``tree``'s sources."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", RUN, "scorecard", "--policy", str(policy), "--out", str(out)],
                   cwd=tree, env=dict(os.environ, PYTHONPATH=str(tree)),
                   check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default=BASELINE, help="the earlier tree: a commit of this repository")
    ap.add_argument("--policy", default="policies/trot.pt", type=Path)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    policy = (ROOT / args.policy).resolve()
    print(describe())
    with tempfile.TemporaryDirectory(prefix="bench_scorecard_") as tmp:
        old = Path(tmp) / "baseline"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(old), args.baseline], cwd=ROOT, check=True)
        try:
            ratios = []
            for k in range(args.rounds):
                before = scorecard_s(old, policy, Path(tmp) / "out_old")
                now = scorecard_s(ROOT, policy, Path(tmp) / "out_new")
                ratios.append(now / before)
                print(f"round {k + 1}: {args.baseline} {before:.1f} s, this tree {now:.1f} s: ratio {now / before:.3f}",
                      flush=True)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old)], cwd=ROOT, check=False)
    print(f"median ratio {statistics.median(ratios):.3f} (target < 0.25) over {args.rounds} rounds")
    print(describe())
    return 0


if __name__ == "__main__":
    sys.exit(main())
