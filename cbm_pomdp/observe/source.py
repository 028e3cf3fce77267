"""Where a problem's observations come from: the ``[observation]`` section of a config.

One observation per step, of one of three kinds (``docs/configuration.md``):

``"bank"`` (default)
    a posterior bank (``--bank`` or ``bank = "file"``; default the embedded bank): rows of
    posteriors over diagnostic labels with the true state of each row. The labels come from the
    bank's ``p_<label>`` columns (and, if ``labels`` is given, must be those); each label maps to a
    non-failed state (``map``, default: the state of the same name). Labels may be fewer than the
    states ("ok / alarm"). A state the chain cannot reach needs no rows.
``"confusion"``
    a vendor's confusion matrix ``matrix[state][label] = P(label | state)`` over hard labels, rows
    the non-failed states in the order of ``[model] states`` (or a table ``{state = [...]}``).
    Policies see a one-hot posterior (:meth:`PosteriorBank.from_confusion`); the POMDP sees the
    label (:meth:`ObservationModel.confusion`).
``"none"``
    no condition monitoring: one uninformative symbol per step (time-based maintenance only).

:class:`ObservationSource` holds the bound bank that the policies' evaluators draw from and builds
the POMDP's observation model from it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cbm_common import InputError
from cbm_common.bank_format import check_labels, prob_column
from cbm_common.config import Section
from cbm_common.labels import DIAGNOSTIC_LABELS
from cbm_pomdp.model import CBMProblem, number_matrix
from cbm_pomdp.observe.bank import PosteriorBank, default_bank
from cbm_pomdp.observe.observation import ENCODER_KINDS, ObservationModel, check_stochastic_rows

__all__ = ["OBSERVATION", "OBSERVATION_KEYS", "OBSERVATION_KINDS", "ObservationSource"]

OBSERVATION_KINDS = ("bank", "confusion", "none")
OBSERVATION_KEYS = ("kind", "bank", "labels", "map", "matrix", "encoder", "smoothing")
#: The ``[observation]`` section of a config file, read by :meth:`ObservationSource.from_config`.
OBSERVATION = Section("observation", OBSERVATION_KEYS)


@dataclass(frozen=True, eq=False)
class ObservationSource:
    """The observations of a problem: their kind and the bank (bound to the problem) they come from.

    Attributes
    ----------
    kind:
        ``"bank"``, ``"confusion"`` or ``"none"``.
    bank:
        The bank policies draw from, its states re-indexed to the problem's non-failed states and its
        labels mapped to states (:meth:`PosteriorBank.for_problem`).
    matrix:
        ``(m, n_labels)`` the confusion matrix (``"confusion"`` only).
    encoder, smoothing:
        How the POMDP's observation model is estimated from a bank (``"bank"`` only; see
        :meth:`ObservationModel.from_bank`).
    """

    kind: str
    bank: PosteriorBank
    matrix: np.ndarray | None = None
    encoder: str = "bins"
    smoothing: float | None = None

    @property
    def labels(self) -> tuple[str, ...]:
        return self.bank.labels

    def observation_model(self, **options: Any) -> ObservationModel:
        """The POMDP's observation model (``options`` go to :meth:`ObservationModel.from_bank`)."""
        if self.kind == "confusion":
            return ObservationModel.confusion(self.matrix, self.bank.labels)
        if self.kind == "none":
            return ObservationModel.uninformative(len(self.bank.state_names))
        opts = {"kind": self.encoder, **({} if self.smoothing is None else {"smoothing": self.smoothing})}
        opts.update(options)
        return ObservationModel.from_bank(self.bank, **opts)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_bank(cls, problem: CBMProblem, bank: PosteriorBank | None = None,
                  label_map: dict[str, str] | None = None) -> ObservationSource:
        """Observations drawn from ``bank`` (default: the embedded bank), bound to ``problem``."""
        b = default_bank() if bank is None else bank
        return cls("bank", b.for_problem(problem, label_map))

    @classmethod
    def confusion(cls, problem: CBMProblem, matrix: Any, labels: Any, label_map: dict[str, str] | None = None,
                  field: str = "observation") -> ObservationSource:
        """A confusion matrix ``matrix[state][label]`` (rows the non-failed states, canonical order)."""
        labs = check_labels(labels, f"{field}.labels")
        Z = number_matrix(f"{field}.matrix", matrix)
        m = problem.n_alive
        if Z.shape != (m, len(labs)):
            raise InputError(f"{field}.matrix", list(Z.shape), f"must be {m}x{len(labs)}: one row per non-failed "
                             f"state ({', '.join(problem.alive)}), one column per label ({', '.join(labs)})")
        Z = check_stochastic_rows(Z, f"{field}.matrix", problem.alive)  # the check of every observation matrix
        ls = _label_states(problem, labs, label_map, field)
        bank = PosteriorBank.from_confusion(Z, labs, problem.alive, ls)
        Z = Z.copy()
        Z.setflags(write=False)
        return cls("confusion", bank, matrix=Z)

    @classmethod
    def none(cls, problem: CBMProblem) -> ObservationSource:
        """No observations: a single label standing for the new state, seen in every state."""
        m = problem.n_alive
        bank = PosteriorBank(np.arange(m), np.ones((m, 1)), source="no observations", labels=("none",),
                             state_names=problem.alive, label_states=np.zeros(1, dtype=np.int64))
        return cls("none", bank)

    @classmethod
    def from_config(cls, problem: CBMProblem, table: dict[str, Any] | None, base_dir: Path | None = None,
                    bank: PosteriorBank | None = None) -> ObservationSource:
        """Read an ``[observation]`` table. ``bank`` (the command line's ``--bank``) overrides the
        table's ``bank`` file; a relative file name is read from ``base_dir`` (the config's folder). A
        ``bank`` for a confusion-matrix or no-monitoring config is refused (it would be ignored)."""
        t = OBSERVATION.check({} if table is None else table)
        kind = t.get("kind", "bank")
        if kind not in OBSERVATION_KINDS:
            raise InputError("observation.kind", kind, f"must be one of {', '.join(OBSERVATION_KINDS)}")
        if bank is not None and kind != "bank":  # a bank given for observations that read none: refused, not ignored
            raise InputError("bank", bank.source or "bank", f'not used: the config\'s observations are kind = "{kind}" '
                             f'({"a confusion matrix" if kind == "confusion" else "no condition monitoring"}); '
                             'leave the bank out, or make the config\'s [observation] kind = "bank"')
        label_map = t.get("map")
        if label_map is not None:
            if not isinstance(label_map, dict) or not all(isinstance(v, str) for v in label_map.values()):
                raise InputError("observation.map", label_map, 'must be a table {label = "state"}')
        if kind == "none":
            for key in ("bank", "labels", "map", "matrix"):
                if key in t:
                    raise InputError(f"observation.{key}", t[key], 'not used with kind = "none"')
            return cls.none(problem)
        if kind == "confusion":
            if "matrix" not in t or "labels" not in t:
                missing = "matrix" if "matrix" not in t else "labels"
                raise InputError(f"observation.{missing}", None, 'required with kind = "confusion"')
            if "bank" in t:
                raise InputError("observation.bank", t["bank"], 'not used with kind = "confusion"')
            matrix = t["matrix"]
            if isinstance(matrix, dict):
                labs = tuple(t["labels"])
                unknown_s = [s for s in matrix if s not in problem.alive]
                if unknown_s:
                    raise InputError(f"observation.matrix.{unknown_s[0]}", matrix[unknown_s[0]],
                                     f"not a non-failed state (states: {', '.join(problem.alive)})")
                miss = [s for s in problem.alive if s not in matrix]
                if miss:
                    raise InputError(f"observation.matrix.{miss[0]}", None, "missing row")
                matrix = [matrix[s] for s in problem.alive]
                return cls.confusion(problem, matrix, labs, label_map)
            # rows follow the user's order of [model] states (the problem keeps it as given_states)
            given_alive = [s for s in problem.given_states if s not in problem.failed]
            rows = matrix if isinstance(matrix, list) else None
            if rows is not None and len(rows) == len(given_alive):
                rows = [rows[given_alive.index(s)] for s in problem.alive]
            return cls.confusion(problem, rows if rows is not None else matrix, t["labels"], label_map)
        for key in ("matrix",):
            if key in t:
                raise InputError(f"observation.{key}", t[key], 'only with kind = "confusion"')
        encoder = t.get("encoder", "bins")
        if encoder not in ENCODER_KINDS:
            raise InputError("observation.encoder", encoder, f"must be one of {', '.join(ENCODER_KINDS)}")
        smoothing = t.get("smoothing")
        if smoothing is not None and (isinstance(smoothing, bool) or not isinstance(smoothing, (int, float))
                                      or not smoothing >= 0):
            raise InputError("observation.smoothing", smoothing, "must be a number >= 0")
        if bank is None and "bank" in t:
            path = t["bank"]
            if not isinstance(path, str):
                raise InputError("observation.bank", path, "must be a file name")
            p = Path(path)
            if not p.is_absolute() and base_dir is not None:
                p = base_dir / p
            bank = PosteriorBank.read(p)
        b = default_bank() if bank is None else bank
        if "labels" in t or problem.is_paper_layout:
            # the paper's states (today's configs, no [model] states) read the paper's four labels
            labs = check_labels(t.get("labels", DIAGNOSTIC_LABELS), "observation.labels")
            miss = [v for v in labs if v not in b.labels]
            if miss:
                raise InputError(f"bank.{prob_column(miss[0])}", b.source or "bank",
                                 f"missing column for label {miss[0]} (the config's labels: {', '.join(labs)})")
            extra = [v for v in b.labels if v not in labs]
            if extra:
                raise InputError("observation.labels", extra[0], f"the bank has label {extra[0]!r}, unknown to the "
                                 f"config (labels: {', '.join(labs)})")
        return cls("bank", b.for_problem(problem, label_map), encoder=str(encoder),
                   smoothing=None if smoothing is None else float(smoothing))


def _label_states(problem: CBMProblem, labels: tuple[str, ...], label_map: dict[str, str] | None,
                  field: str) -> np.ndarray:
    alive = problem.alive
    mp = dict(label_map or {})
    for lab in mp:
        if lab not in labels:
            raise InputError(f"{field}.map.{lab}", mp[lab], f"not a label (labels: {', '.join(labels)})")
    out = []
    for lab in labels:
        target = mp.get(lab, lab if lab in alive else None)
        if target is None or target not in alive:
            raise InputError(f"{field}.map.{lab}", target, f"label {lab!r} maps to no non-failed state "
                             f"(states: {', '.join(alive)})")
        out.append(alive.index(target))
    return np.array(out, dtype=np.int64)
