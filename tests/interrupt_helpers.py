"""Real signals for interrupt tests: run a command in its own process group and have it signal
itself (SIGINT like a Ctrl-C on a terminal, SIGKILL like a killed job) just before it renames a
finished file into place (tests/kill_hook/sitecustomize.py)."""

import contextlib
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
HOOK = Path(__file__).resolve().parent / "kill_hook"


@contextlib.contextmanager
def swallowed_interrupts(after=lambda: True):
    """Within the block, a KeyboardInterrupt that Python printed and ignored (raised in a finaliser:
    a generator the garbage collector closes, a ``__del__``; a real Ctrl-C there goes the same way)
    is noted in the list this yields instead of reported, once ``after()`` is true; any other
    unraisable exception goes to the previous hook."""
    seen, prev = [], sys.unraisablehook

    def hook(unraisable):
        if after() and isinstance(unraisable.exc_value, KeyboardInterrupt):
            seen.append(unraisable)
        else:
            prev(unraisable)

    sys.unraisablehook = hook
    try:
        yield seen
    finally:
        sys.unraisablehook = prev


def run_killed(cmd, signal_name=None, name=None, timeout=300, env=None):
    """Run ``cmd`` (a list) in a new process group from the repository root (with ``env``, default
    this process's), signalled with ``signal_name`` ("SIGINT", "SIGKILL"; None: not signalled) just
    before its first rename into a file called ``name`` (a glob pattern; "<name> after": just after
    it); returns the CompletedProcess (text output)."""
    env = dict(os.environ if env is None else env)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(HOOK), str(REPO), str(HOOK.parent), env.get("PYTHONPATH")) if p)
    env.pop("REGRIND_TEST_KILL", None)
    if signal_name is not None:
        env["REGRIND_TEST_KILL"] = f"{signal_name} {name}"
    return subprocess.run([str(c) for c in cmd], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=timeout, start_new_session=True)


def hidden(folder):
    """The names of the hidden files (temporary files, journals, probes) in ``folder``."""
    return sorted(p.name for p in Path(folder).iterdir() if p.name.startswith("."))


def write_set(src, seed, *outs):
    """Write, together (`written_together`), the demo ``src`` as ``outs[0]`` (provenance seed
    ``seed``) and a small text file at each other path of ``outs`` (an artifact and its plots)."""
    from stages.common.artifacts import atomic_path, provenance, written_together
    from stages.common.demo import read_demo, write_demo

    with written_together():
        write_demo(outs[0], read_demo(src), provenance("test", seed=int(seed)), force=True)
        for p in outs[1:]:
            with atomic_path(p, force=True) as tmp:
                Path(tmp).write_text(f"plot of seed {seed}")


WRITE_SET = "import sys; from interrupt_helpers import write_set; write_set(*sys.argv[1:])"


def write_folder(path, text):
    """Write, as one folder (`atomic_dir`), ``path`` holding a.txt and sub/b.txt with ``text``."""
    from stages.common.artifacts import atomic_dir

    with atomic_dir(path, force=True) as tmp:
        (tmp / "a.txt").write_text(text)
        (tmp / "sub").mkdir()
        (tmp / "sub" / "b.txt").write_text(text)


WRITE_FOLDER = "import sys; from interrupt_helpers import write_folder; write_folder(*sys.argv[1:])"


def train_final_writes(bundle, out):
    """regrind-train's last step (`stages.train.train.write_outputs`) for the params and meta of
    the policy ``bundle`` (a toy one), with the run's rows from ``out``/metrics.jsonl.partial."""
    import json

    from stages.common.artifacts import read_npz
    from stages.train.train import is_eval_row, write_outputs

    art = read_npz(bundle, "policy")
    rows = [json.loads(line) for line in (Path(out) / "metrics.jsonl.partial").read_text().splitlines()]
    write_outputs(out, art.data, art.provenance, art.meta, [r for r in rows if is_eval_row(r)],
                  [r for r in rows if not is_eval_row(r)])


TRAIN_FINAL_WRITES = "import sys; from interrupt_helpers import train_final_writes; train_final_writes(*sys.argv[1:])"


FIRST_ROW = '{"env_steps": 0, "eval/avg_episode_length": 15.0, "eval/episode_reward": 5.0, "walltime_s": 1.0}\n'


def toy_train_state(arrays, env_steps):
    """(training state, env state, logger state) as `stages.train.ppo.train` hands them to its
    checkpoint callback, at toy size (4 envs on one device), its learner's parameters the
    ``params/...`` ``arrays`` of a bundle (so the state file is that bundle's pair)."""
    import numpy as np
    from brax.envs.base import State

    from stages.train.ppo import uint64

    ts = {"env_steps": uint64(env_steps), "key": np.zeros(2, np.uint32)}
    for name, v in arrays.items():
        if name.startswith("params/"):
            _, group, rest = name.split("/", 2)
            *path, leaf = (_LEARNER[group] + "/" + rest).split("/")
            node = ts
            for k in path:
                node = node.setdefault(k, {})
            node[leaf] = v
    ps = type("Data", (), {"qpos": np.zeros((1, 4, 3)), "qvel": np.zeros((1, 4, 2))})()
    env = State(pipeline_state=ps, obs={"state": np.zeros((1, 4, 5))}, reward=np.zeros((1, 4)),
                done=np.zeros((1, 4)), metrics={}, info={"counter": np.full((1, 4), env_steps // 4, np.int32)})
    return ts, env, {}


def train_first_checkpoint(bundle, out):
    """regrind-train's first checkpoint of a run that does not continue ``out``'s bundle
    (`stages.train.train.write_checkpoint` with the run's rows so far, `FIRST_ROW`, and its
    training state, a toy one) for the params of the policy ``bundle`` (a toy one), its meta
    marked ``complete: false``."""
    import numpy as np

    from stages.common.artifacts import read_npz
    from stages.train.resume import state_meta
    from stages.train.train import write_checkpoint

    art = read_npz(bundle, "policy")
    # (the arrays `state_arrays` makes of `toy_train_state`, named here: what is interrupted is the writing)
    arrays = {"training/" + _LEARNER[name.split("/")[1]] + "/" + name.split("/", 2)[2]: v
              for name, v in art.data.items() if name.startswith("params/")}
    arrays["env/info/counter"] = np.zeros(4, np.int32)
    state = (arrays, state_meta(0, art.meta["network"], 4, 1))
    write_checkpoint(out, art.data, art.provenance, dict(art.meta, complete=False), FIRST_ROW, state)


# a bundle's parameter groups in the training state
_LEARNER = {"normalizer": "normalizer_params", "policy": "params/policy", "value": "params/value"}


TRAIN_FIRST_CHECKPOINT = ("import sys; from interrupt_helpers import train_first_checkpoint; "
                          "train_first_checkpoint(*sys.argv[1:])")


def fake_rollout(env, num_episodes, seed=0, policy=None):
    """A stand-in for `stages.evaluate.evaluate.rollout` that compiles nothing: every episode
    holds the scene's initial pose for the whole episode (the object shifted by seed x 1 mm), with
    a keypoint error set by the seed. What regrind-evaluate writes from it is the real path."""
    import numpy as np

    from stages.evaluate.evaluate import Rollouts

    S, m, L = env.episode_steps, env.mj_model, env.layout
    qpos = np.tile(np.asarray(m.qpos0, float), (num_episodes, S, 1))
    qpos[..., L.object_qadr] += 0.001 * seed
    return Rollouts(keypoint_error=np.full((num_episodes, S), 0.01 * (1 + seed % 5)), length=np.full(num_episodes, S),
                    success=np.zeros(num_episodes, bool), termination=np.full(num_episodes, ""),
                    reward=np.zeros(num_episodes), dt=float(env.dt), qpos=qpos,
                    ref_index=np.tile(np.arange(S, dtype=np.int32), (num_episodes, 1)))


def evaluate_with_fake_rollouts(*args):
    """regrind-evaluate ARGS with `fake_rollout` in place of the episodes (its outputs written as always)."""
    import stages.evaluate.evaluate as ev
    from stages.evaluate.cli import main

    ev.rollout = fake_rollout
    main([str(a) for a in args])


EVALUATE = "import sys; from interrupt_helpers import evaluate_with_fake_rollouts as e; e(*sys.argv[1:])"
