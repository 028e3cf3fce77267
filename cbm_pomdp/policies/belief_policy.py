"""The CBM belief policy: alpha vectors (plans) over the belief, run by the belief filter.

A :class:`POMDPPolicy` holds the problem, the observation model and the solver's plans
``(cost_k, length_k, action_k)`` (:mod:`cbm_pomdp.solvers.renewal_bounds`), compared at the solved rate ``g``:
``A_k = cost_k - g * length_k``. In a step it encodes the posterior to a symbol, updates the belief
(:func:`cbm_pomdp.observe.belief.bayes_update`) and takes the action of the plan minimising ``A_k . b``.
Beliefs range over the problem's ``m`` alive states (canonical order, 0 = new). ``info`` is the
decision belief of the previous step: ``e_new`` after a renewal, ``b(s) (1 - detect[s])``
normalised after a clean inspection (``e_new`` under perfect inspection).

It satisfies :class:`~cbm_pomdp.protocols.Policy` and offers the Monte Carlo hook ``mc_kernel``
(:mod:`cbm_pomdp.evaluation.montecarlo`): the bank rows' symbols are computed once, the filter and the decision
run compiled (:mod:`cbm_pomdp.policies._belief_kernels`).

File format (JSON, ``schema_version`` 1; written atomically by :meth:`POMDPPolicy.save`)::

    {"schema_version": 1, "kind": "cbm-pomdp-policy", "name": ..., "rate": g,
     "lower_bound": ..., "upper_bound": ..., "problem": {CBMProblem.to_dict()},
     "observation": {ObservationModel.to_dict()}, "states": [alive state names], "labels": [label names],
     "plans": {"cost": [[m floats], ...], "length": [[...], ...], "action": [int, ...]}}

``states`` and ``labels`` (written since the general model; a file without them, such as an old
paper file, still loads) are checked against the problem and the observation model on loading.

Actions are :class:`~cbm_pomdp.model.Action` values (0 NONE, 1 PM, 2 IN). The CLI's default file is
:data:`DEFAULT_POLICY_PATH` in the working directory.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from cbm_common import InputError, atomic_output
from cbm_pomdp.model import Action, CBMProblem, State
from cbm_pomdp.observe.belief import MaintenancePOMDP, bayes_update, e_new
from cbm_pomdp.observe.observation import ObservationModel
from cbm_pomdp.policies import _belief_kernels as PK
from cbm_pomdp.protocols import MCKernel

__all__ = ["DEFAULT_POLICY_PATH", "SCHEMA_VERSION", "POMDPPolicy"]

SCHEMA_VERSION = 1
#: Where ``cbm solve --solver pbvi`` saves the policy when ``--out`` is not given.
DEFAULT_POLICY_PATH = Path("cbm_pomdp_policy.json")


class POMDPPolicy:
    """Alpha-vector policy of the CBM POMDP (see the module docstring).

    Parameters
    ----------
    pomdp:
        The maintenance POMDP (problem and observation model) the plans were computed for.
    cost, length:
        ``(K, m)`` expected cost and number of steps of each plan from a decision belief ``e_s``.
    action:
        ``(K,)`` the first action of each plan (NONE, PM or IN).
    rate:
        The cost rate ``g`` at which plans are compared.
    """

    def __init__(self, pomdp: MaintenancePOMDP, cost: np.ndarray, length: np.ndarray, action: np.ndarray,
                 rate: float, lower: float = math.nan, upper: float = math.nan, name: str = "POMDP") -> None:
        cost = np.ascontiguousarray(cost, dtype=float)
        length = np.ascontiguousarray(length, dtype=float)
        action = np.ascontiguousarray(action, dtype=np.int64)
        m = pomdp.m
        if cost.ndim != 2 or cost.shape[1] != m or cost.shape[0] < 1 or length.shape != cost.shape:
            raise InputError("policy.plans", list(cost.shape),
                             f"cost and length must both be (K, {m}) with K >= 1 (one column per alive state)")
        if action.shape != (cost.shape[0],) or not np.all(np.isin(action, [0, 1, 2])):
            raise InputError("policy.plans.action", action.tolist()[:10], "one action 0/1/2 (NONE/PM/IN) per plan")
        if not (np.all(np.isfinite(cost)) and np.all(np.isfinite(length)) and math.isfinite(rate)):
            raise InputError("policy.plans", "non-finite", "plans and rate must be finite")
        self.pomdp = pomdp
        self.problem, self.obs = pomdp.problem, pomdp.obs
        self.cost, self.length, self.actions = cost, length, action
        self.rate = float(rate)
        self.lower, self.upper = float(lower), float(upper)
        self.A = np.ascontiguousarray(cost - self.rate * length)
        self.name = name

    # ------------------------------------------------------------------ the policy
    def value(self, b: np.ndarray) -> np.ndarray:
        """Upper bound ``min_k A_k . b`` on ``V_g`` at ``(n, m)`` (or ``(m,)``) decision beliefs."""
        return (np.atleast_2d(b) @ self.A.T).min(axis=1)

    def act(self, b: np.ndarray) -> Action:
        """The action at the decision belief ``b``."""
        return Action(int(self.actions[int(np.argmin(self.A @ np.asarray(b, dtype=float)))]))

    def initial_info(self) -> np.ndarray:
        return e_new(self.pomdp.m)

    def belief_after(self, info: np.ndarray, posterior: np.ndarray) -> np.ndarray:
        """The decision belief after this step's posterior (the step did not fail)."""
        o = int(self.obs.encode(posterior)[0])
        return bayes_update(info, o, self.pomdp.Pa, self.pomdp.Z)[0]

    def action(self, info: np.ndarray, posterior: np.ndarray) -> Action:
        return self.act(self.belief_after(info, posterior))

    def update(self, info: np.ndarray, action: Action, posterior: np.ndarray, revealed: State | None) -> np.ndarray:
        b = self.belief_after(info, posterior)
        if revealed is not None and int(revealed) == 0:  # a clean inspection
            return self.pomdp.inspect(b)[1][0]
        return b

    def mc_kernel(self, probs: np.ndarray):
        """The compiled hook of :mod:`cbm_pomdp.evaluation.montecarlo` (symbols of the evaluator's rows precomputed)."""
        sym = np.ascontiguousarray(self.obs.encode(probs), dtype=np.int64)
        params = (np.ascontiguousarray(self.pomdp.detection, dtype=np.float64), np.ascontiguousarray(self.pomdp.Pa),
                  np.ascontiguousarray(self.pomdp.Z), sym, self.A, self.actions)
        return MCKernel(PK.belief_init, PK.belief_act, PK.belief_update, params, 3 * self.pomdp.m)

    # ------------------------------------------------------------------ persistence
    def to_dict(self) -> dict[str, Any]:
        return {
            "schema_version": SCHEMA_VERSION, "kind": "cbm-pomdp-policy", "name": self.name, "rate": self.rate,
            "lower_bound": None if not math.isfinite(self.lower) else self.lower,
            "upper_bound": None if not math.isfinite(self.upper) else self.upper,
            "problem": self.problem.to_dict(), "observation": self.obs.to_dict(),
            "states": list(self.problem.alive), "labels": list(self.obs.labels),
            "plans": {"cost": self.cost.tolist(), "length": self.length.tolist(), "action": self.actions.tolist()},
        }

    def save(self, path: str | Path) -> Path:
        """Write the policy as JSON (atomically: nothing half-written on failure)."""
        p = Path(path)
        with atomic_output(p, "out") as tmp:
            Path(tmp).write_text(json.dumps(self.to_dict(), indent=1))
        return p

    @classmethod
    def load(cls, path: str | Path) -> POMDPPolicy:
        """Read a policy written by :meth:`save`; a bad file raises :class:`InputError` naming it."""
        p = Path(path)
        if not p.is_file():
            raise InputError("policy", str(p), "policy file not found")
        try:
            d = json.loads(p.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError("policy", str(p), f"not a JSON policy file ({exc})") from None
        if not isinstance(d, dict) or d.get("kind") != "cbm-pomdp-policy":
            raise InputError("policy", str(p), "not a cbm-pomdp policy file")
        if d.get("schema_version") != SCHEMA_VERSION:
            raise InputError("policy", str(p), f"schema_version {d.get('schema_version')!r} (expected 1)")
        try:
            plans = d["plans"]
            problem = CBMProblem.from_dict(d["problem"], name=str(d.get("name", "POMDP")))
            obs = ObservationModel.from_dict(d["observation"])
            for key, have in (("states", list(problem.alive)), ("labels", list(obs.labels))):
                if key in d and list(d[key]) != have:
                    raise InputError(f"policy.{key}", d[key], f"do not match the file's model ({', '.join(have)})")
            return cls(MaintenancePOMDP(problem, obs),
                       np.asarray(plans["cost"], float),
                       np.asarray(plans["length"], float), np.asarray(plans["action"]), float(d["rate"]),
                       _num(d.get("lower_bound")), _num(d.get("upper_bound")), name=str(d.get("name", "POMDP")))
        except InputError as exc:
            raise InputError("policy", str(p), f"{exc.field}: {exc.problem}") from None
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError("policy", str(p), f"malformed policy file ({type(exc).__name__}: {exc})") from None

    def __repr__(self) -> str:
        return f"POMDPPolicy(name={self.name!r}, plans={len(self.actions)}, rate={self.rate:.6g})"


def _num(v: Any) -> float:
    return math.nan if v is None else float(v)
