"""A policy file is trusted only after its checks: invariants, digest, nesting, size; bounded memory per reader."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from cbm_common import InputError
from cbm_pomdp.case import example
from cbm_pomdp.policies import belief_policy as BP
from cbm_pomdp.policies.belief_policy import POMDPPolicy, problem_digest


@pytest.fixture(scope="module")
def saved(example_policy):
    """The pump's solved policy as its file's dict (the pump has imperfect inspection and 3 labels)."""
    path, res = example_policy("pump")
    return json.loads(path.read_text()), res


def _write(tmp_path, d, name="p.json"):
    path = tmp_path / name
    path.write_text(json.dumps(d))
    return path


def test_a_saved_policy_carries_its_digest_and_satisfies_the_invariants(saved, tmp_path):
    d, res = saved
    assert d["problem_digest"] == problem_digest(example("pump").problem)
    # what the solver writes meets every invariant the reader checks (an independent source: the solver)
    assert d["lower_bound"] <= d["rate"] <= d["upper_bound"]
    length, act = np.array(d["plans"]["length"]), np.array(d["plans"]["action"])
    assert length.min() >= 0 and length[act == 0].min() >= 1
    pol = POMDPPolicy.load(_write(tmp_path, d))
    np.testing.assert_array_equal(pol.A, res.policy.A)
    # the step length is a label: another step keeps the digest, another cost changes it
    prob = example("pump").problem
    assert problem_digest(prob.replace(step="1 day")) == problem_digest(prob)
    assert problem_digest(prob.replace(c_i=prob.c_i + 1)) != problem_digest(prob)
    pol.check_problem(prob.replace(step="1 day"))
    with pytest.raises(InputError, match="solved for another problem"):
        pol.check_problem(prob.replace(c_i=prob.c_i + 1), "config", "other.toml")


def _set(path, value):
    def change(d):
        node = d
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
    return change


BROKEN = [
    (_set(["rate"], -1.0), "policy.rate = -1.0: must be >= 0"),
    (_set(["rate"], 1e6), "policy.rate = 1000000.0: must lie within the bounds"),
    (_set(["lower_bound"], 1e6), "policy.lower_bound"),
    (_set(["upper_bound"], float("inf")), "policy.upper_bound = inf: must be a finite number"),
    (_set(["rate"], float("nan")), "policy.rate = nan: must be a finite number"),
    (_set(["rate"], "3"), "must be a finite number"),
    (_set(["plans", "length", 0, 0], -2.0), "policy.plans.length[0]"),
    (_set(["plans", "cost", 1], [-1.0, 0.0, 0.0]), "policy.plans.cost[1]"),
    (_set(["plans", "action", 0], 1.0), "policy.plans.action"),
    (_set(["plans", "action", 0], "0"), "policy.plans.action"),
    (_set(["plans", "cost", 0, 0], [1.0]), "policy.plans.cost[0]"),
    (_set(["problem_digest"], "0" * 64), "policy.problem_digest"),
    (_set(["problem", "costs", "inspection"], 3.0), "policy.problem_digest"),  # the problem edited afterwards
    (_set(["problem", "model", "transition", 0, 0], 0.5),
     "model.transition[new] = [0.5, 0.08, 0.0, 0.0]: row must sum to 1"),
    (_set(["observation", "Z", 0, 0], float("nan")), "observation.Z"),
    (_set(["name"], ["x"]), "policy.name"),
    (_set(["plans"], [1, 2]), "policy.plans"),
]


@pytest.mark.parametrize("change,message", BROKEN)
def test_every_broken_invariant_is_one_input_error_naming_the_entry(saved, tmp_path, change, message):
    d = copy.deepcopy(saved[0])
    change(d)
    with pytest.raises(InputError, match="policy") as err:
        POMDPPolicy.load(_write(tmp_path, d))
    assert message in str(err.value)
    assert len(str(err.value).splitlines()) == 1


def test_a_continue_plan_shorter_than_one_step_is_refused(saved, tmp_path):
    d = copy.deepcopy(saved[0])
    k = d["plans"]["action"].index(0)
    d["plans"]["length"][k] = [0.5] * len(d["plans"]["length"][k])
    with pytest.raises(InputError, match=r"lengths must be >= 1"):
        POMDPPolicy.load(_write(tmp_path, d))


def test_an_older_file_without_digest_still_loads(saved, tmp_path):
    d = copy.deepcopy(saved[0])
    del d["problem_digest"]
    assert POMDPPolicy.load(_write(tmp_path, d)).rate == d["rate"]


@pytest.mark.parametrize("text", ["[" * 100_000, '{"a":' * 100_000, "1" * 10_000, "\x00\xff\xfe"])
def test_deep_or_odd_json_is_one_error_line(tmp_path, text):
    path = tmp_path / "deep.json"
    path.write_bytes(text.encode("latin-1"))
    with pytest.raises(InputError, match="policy") as err:
        POMDPPolicy.load(path)
    assert len(str(err.value).splitlines()) == 1


def test_a_file_too_large_for_memory_is_refused_before_reading(saved, tmp_path, monkeypatch):
    path = _write(tmp_path, saved[0])
    size = path.stat().st_size
    with pytest.raises(InputError, match="would need about"):
        POMDPPolicy.load(path, max_memory=size)  # parsing needs more than the file's own bytes

    def no_read(*a, **k):
        raise AssertionError("read before the size check")

    monkeypatch.setattr(BP.Path, "read_text", no_read)
    with pytest.raises(InputError, match="would need about"):
        POMDPPolicy.load(path, max_memory=size)


def test_best_plan_in_blocks_equals_the_dense_argmin(saved, monkeypatch):
    pol = saved[1].policy
    rng = np.random.default_rng(3)
    B = rng.dirichlet(np.ones(pol.pomdp.m), size=1000)
    dense = np.argmin(B @ pol.A.T, axis=1)
    monkeypatch.setattr(BP, "BLOCK_BYTES", 8 * len(pol.A) * 7)  # blocks of 7 beliefs
    np.testing.assert_array_equal(pol.best_plan(B), dense)
    np.testing.assert_allclose(pol.value(B), (B @ pol.A.T).min(axis=1))
    cont = pol.actions == 0
    np.testing.assert_array_equal(pol.best_plan(B, among=cont),
                                  np.flatnonzero(cont)[np.argmin(B @ pol.A[cont].T, axis=1)])
