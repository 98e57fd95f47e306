"""Ship a trained chain into the repository: policies/<task>-<hand>/ with the bundle, its metrics
and curves, and record.json (the cards, GPU wall time per link with the compile, env steps, the
exact commands, and where the evaluation first reached the bar).

    python benchmarks/ship_policy.py RUN_DIR --reference reference.npz [--evaluation evaluation.json]
        [--commands FILE] [--out policies/<pair>]

RUN_DIR holds a chain's policy.npz, metrics.jsonl and training.png (regrind-train --continue);
the reference it was trained on ships beside it (the CPU test evaluates on it); --evaluation, a
64-episode regrind-evaluate report of the policy, sets the bar the CI test holds it to (`ci_bar`,
what 4 episodes must show: at least 3 of 4 successes for a policy at >= 95 %, and at most 1.5x
its mean keypoint error); --commands is a text file with the command of every link, one per line,
recorded verbatim.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

MAX_BUNDLE_BYTES = 5 * 1024 * 1024
BAR_SUCCESS = 0.95
BAR_KEYPOINT_M = 0.010  # the bar on the mean object keypoint error


def first_at_bar(rows: list[dict], bar: float = BAR_SUCCESS, max_error_m: float | None = None) -> dict | None:
    """The first evaluation row whose success rate reaches ``bar`` (and whose mean keypoint error
    is at most ``max_error_m``, where given), or None."""
    for r in rows:
        err = r.get("eval/keypoint_error_m")
        if r.get("eval/success_rate", 0.0) >= bar and (max_error_m is None or (err is not None and err <= max_error_m)):
            return {"env_steps": r["env_steps"], "success_rate": r["eval/success_rate"], "keypoint_error_m": err}
    return None


def evaluation_summary(evaluation: Path) -> dict:
    """A regrind-evaluate report as the record lists it (its file, starts, episodes, success, error)."""
    from stages.common.artifacts import read_json

    a = read_json(evaluation, "evaluation")
    return {"file": evaluation.name, "starts": a.provenance.get("config", {}).get("starts", "demo"),
            "num_episodes": a.data["num_episodes"], "success_rate": a.data["success_rate"],
            "keypoint_error_mean_m": a.data["keypoint_error_mean_m"]}


def ci_bar(evaluation: Path) -> dict:
    """What a 4-episode CPU check must show of a policy with this 64-episode report: 3 of 4
    successes at >= 95 % (P = 0.986), one fewer than its expected count otherwise; at most 1.5x
    its mean keypoint error."""
    from stages.common.artifacts import read_json

    d = read_json(evaluation, "evaluation").data
    sr = float(d["success_rate"])
    need = 3 if sr >= BAR_SUCCESS else max(int(sr * 4) - 1, 0)
    return {"success_rate": need / 4, "keypoint_error_mean_m": 1.5 * float(d["keypoint_error_mean_m"]),
            "from": {"num_episodes": d["num_episodes"], "success_rate": sr,
                     "keypoint_error_mean_m": d["keypoint_error_mean_m"]}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--reference", type=Path, required=True)
    # (again for more reports, e.g. the augmented starts': the first sets the CI bar)
    ap.add_argument("--evaluation", type=Path, action="append", default=[])
    ap.add_argument("--commands", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    from stages.common.policy import read_policy
    from stages.train.train import is_eval_row

    bundle = read_policy(args.run_dir / "policy.npz")
    pair = f"{bundle.meta['task']}-{bundle.meta['hand']}"
    out = args.out or ROOT / "policies" / pair
    size = (args.run_dir / "policy.npz").stat().st_size
    if size > MAX_BUNDLE_BYTES:
        sys.exit(f"error: {args.run_dir / 'policy.npz'}: {size} bytes; a shipped bundle is at most {MAX_BUNDLE_BYTES}")
    out.mkdir(parents=True, exist_ok=True)
    for name in ("policy.npz", "metrics.jsonl", "training.png"):
        shutil.copyfile(args.run_dir / name, out / name)
    shutil.copyfile(args.reference, out / "reference.npz")
    rows = [json.loads(line) for line in (args.run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]
    evals = [r for r in rows if is_eval_row(r)]
    links = bundle.meta.get("links", [])
    record = {
        "pair": pair,
        "env_steps": int(bundle.meta["env_steps"]),
        "complete": bool(bundle.meta["complete"]),
        "devices": sorted({link["device"] for link in links}),
        "gpu_wall_s": round(sum(link["wall_s"] for link in links), 1),
        "links": links,
        "support_level": bundle.meta.get("support_level"),
        "first_eval_at_bar": first_at_bar(evals),
        "first_eval_at_both_bars": first_at_bar(evals, max_error_m=BAR_KEYPOINT_M),
        "cpu_evaluations": [evaluation_summary(e) for e in args.evaluation],
        "last_eval": {k: v for k, v in (evals[-1] if evals else {}).items()
                      if k in ("env_steps", "eval/success_rate", "eval/keypoint_error_m", "eval/avg_episode_length")},
        "commands": (args.commands.read_text().splitlines() if args.commands else []),
        "ci_bar": ci_bar(args.evaluation[0]) if args.evaluation else None,
    }
    (out / "record.json").write_text(json.dumps(record, indent=1) + "\n")
    print(f"shipped {pair} ({record['env_steps']:,d} env steps, {record['gpu_wall_s']:.0f} s on "
          f"{', '.join(record['devices'])}) -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
