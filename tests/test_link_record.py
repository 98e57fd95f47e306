"""benchmarks/link_record.py: a chain folder's metrics rows split into links where the per-link
clock goes back, and each link's phases read from brax's row fields, checked on rows written by
hand with known times."""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def link_record():
    spec = importlib.util.spec_from_file_location("link_record", ROOT / "benchmarks" / "link_record.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _eval(steps, wall, eval_wall, train_wall=None, sps=None):
    row = {"env_steps": steps, "walltime_s": wall, "eval/walltime": eval_wall, "eval/success_rate": 0.0}
    if train_wall is not None:
        row |= {"training/walltime": train_wall, "training/sps": sps}
    return row


def test_links_split_where_the_clock_goes_back_and_phases_are_read(link_record):
    fresh = [_eval(0, 90.0, 60.0), _eval(100, 180.0, 62.5, 88.0, 30.0),
             {"env_steps": 150, "walltime_s": 200.0, "train/support": 0.6},  # a training-metrics row
             _eval(200, 220.0, 65.0, 125.0, 70.0), _eval(300, 260.0, 67.5, 162.0, 80.0)]
    resumed = [_eval(400, 120.0, 30.0, 60.0, 20.0), _eval(500, 150.0, 33.0, 85.0, 90.0)]
    links = link_record.split_links(fresh + resumed)
    assert [len(x) for x in links] == [5, 2]
    a, b = (link_record.summarise(x) for x in links)
    assert a == {"first_evaluation_s": 90.0, "first_epoch_s": 88.0, "steady_training_env_steps_per_s": 75,
                 "evaluation_pass_s": 2.5, "env_steps": 300}
    assert b == {"first_evaluation_s": 120.0, "first_epoch_s": 60.0, "steady_training_env_steps_per_s": 90,
                 "evaluation_pass_s": 3.0, "env_steps": 500}
