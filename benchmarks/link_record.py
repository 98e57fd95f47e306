"""Summarise the training links run by ``gpu_train.sh`` in one folder (record.json, metrics.jsonl):
where each link's wall time went and what the chain learned, as a table and a JSON under
``benchmarks/results/``.

    python benchmarks/link_record.py RUN_DIR --pair scissors-leap --commit SHA [--out FILE.json]

A chain's links share the folder's metrics.jsonl; a link starts where the rows' clock
(``walltime_s``, per link) goes back. Per link, from its evaluation rows: the wall time to its first
evaluation (a fresh link: the env build and the evaluator's compile and run; a resumed one: the env
build, the state's load and the first epoch), its first training epoch (compile included), the
steady epochs' env steps/s, and one evaluation pass (brax's ``eval/walltime`` is cumulative: the
increments are the passes).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CURVE_KEYS = ("env_steps", "walltime_s", "eval/success_rate", "eval/keypoint_error_m", "eval/avg_episode_length",
              "train/success_rate", "train/support", "train/keypoint_error", "train/episode_length",
              "train/reward/contacts")


def split_links(rows: list[dict]) -> list[list[dict]]:
    """The rows of each link, in order: a new link starts where ``walltime_s`` goes back."""
    links: list[list[dict]] = []
    for r in rows:
        if not links or r["walltime_s"] < links[-1][-1]["walltime_s"]:
            links.append([])
        links[-1].append(r)
    return links


def summarise(rows: list[dict]) -> dict:
    """Phase timings [s] and throughput [env steps/s] of one link's metrics rows."""
    evals = [r for r in rows if "eval/walltime" in r]
    epochs = [r for r in evals if "training/walltime" in r]
    out = {"first_evaluation_s": round(evals[0]["walltime_s"], 1) if evals else None,
           "first_epoch_s": round(epochs[0]["training/walltime"], 1) if epochs else None}
    steady = [b["training/sps"] for b in epochs[1:]]
    out["steady_training_env_steps_per_s"] = round(sum(steady) / len(steady)) if steady else None
    passes = [b["eval/walltime"] - a["eval/walltime"] for a, b in zip(evals[:-1], evals[1:], strict=True)]
    out["evaluation_pass_s"] = round(sum(passes) / len(passes), 2) if passes else None
    out["env_steps"] = rows[-1]["env_steps"] if rows else 0
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--pair", required=True)
    ap.add_argument("--commit", required=True, help="the commit the link ran")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    record = json.loads((args.run_dir / "record.json").read_text())
    rows = [json.loads(line) for line in (args.run_dir / "metrics.jsonl").read_text().splitlines() if line.strip()]
    links = [summarise(link) for link in split_links(rows)]
    # each link's card and wall time from the bundle (meta.links), where the chain's links may have
    # run on different cards: the record.json is the last link's only
    if (args.run_dir / "policy.npz").exists():
        sys.path.insert(0, str(ROOT))
        from stages.common.policy import read_policy

        meta_links = read_policy(args.run_dir / "policy.npz").meta.get("links", [])
        if len(meta_links) == len(links):
            for link, m in zip(links, meta_links, strict=True):
                link["device"], link["wall_s"] = m.get("device"), m.get("wall_s")
    curve = [{k: r[k] for k in CURVE_KEYS if k in r} for r in rows]
    result = {"benchmark": f"the training links of {args.pair} (benchmarks/gpu_train.sh), its recipe as committed",
              "device": record["device"], "devices": sorted({link.get("device") or record["device"] for link in links}),
              "commit": args.commit, "last_command": record["command"],
              # the reference the last link trained on, by content (None before run_record.py kept it)
              "reference_sha256": record.get("reference_sha256"),
              "last_wall_s": record["wall_s"], "last_exit_code": record["exit_code"],
              # (entries before, after) the last link: equal where every program was a cache hit
              "last_compilation_cache_entries": record.get("compilation_cache_entries"),
              "env_steps": links[-1]["env_steps"] if links else 0, "links": links, "curve": curve}
    print(f"{args.pair} on {record['device']} ({args.commit[:8]}): {result['env_steps']:,d} env steps, "
          f"{len(links)} link(s), the last {record['wall_s']:.0f} s")
    for i, link in enumerate(links):
        print(f"  link {i}: " + ", ".join(f"{k} {v}" for k, v in link.items()))
    print(f"  {'env_steps':>12s} {'eval success':>12s} {'eval err mm':>11s} {'train success':>13s} {'support':>8s}")
    for r in curve:
        e = r.get("eval/keypoint_error_m")
        print(f"  {r['env_steps']:12,d} {r.get('eval/success_rate', float('nan')):12.2f} "
              f"{1000 * e if e is not None else float('nan'):11.1f} {r.get('train/success_rate', float('nan')):13.2f} "
              f"{r.get('train/support', float('nan')):8.3f}")
    from results_files import slug

    out = args.out or ROOT / "benchmarks" / "results" / f"train_link_{slug(args.pair)}_{slug(record['device'])}.json"
    out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
