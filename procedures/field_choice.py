"""Which field a session's fit expects at each reading (issue 12): `--field CHOICE`.

- "reference": the site field plus the variation the reference magnetometer saw at the
  reading (procedures.reference_align). Readings the reference does not cover (a gap in
  its record, before its first or after its last frame) get no variation and their own
  field block instead: one per run of consecutive uncovered readings, its total field and
  dip floated (the dip alone when the total cannot be told apart).
- "float-plateau": the dip floated per temperature plateau. Not the total field: with the
  sensitivities linear in temperature, a total field per plateau is told apart from them
  only through the curvature of K(T), so poorly that the fit moved the sensitivities by
  the error (a constant simulated field: totals 50350 +- 274 and 50743 +- 583 nT, the
  verification failed by 544 and 741 nT at 95 and 120 deg C; dip alone passes).
- "float-block": total field and dip floated per block of `block_s` seconds of run time.
- "fixed": the site field the bench file states, constant (what every fit did before).

Default: "reference" when the session has reference frames, else "fixed" (every older
session's fit is unchanged).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from procedures.errors import ProceduresInputError

if TYPE_CHECKING:
    from procedures.reference_align import ReferenceAlignment

FIELD_CHOICES = ("reference", "float-plateau", "float-block", "fixed")
REFERENCE, FLOAT_PLATEAU, FLOAT_BLOCK, FIXED = FIELD_CHOICES
#: each choice in words (the summary's line and the certificate say it so)
CHOICE_TEXTS = {
    REFERENCE: "site field plus the variation the reference magnetometer saw at each "
               "reading (time-aligned, linearly interpolated)",
    FLOAT_PLATEAU: "dip floated per temperature plateau",
    FLOAT_BLOCK: "total field and dip floated per block of run time",
    FIXED: "the site field as stated, constant over the run",
}
#: the block length of "float-block" when none is given, and the lengths accepted (s)
DEFAULT_BLOCK_S = 600.0
BLOCK_S_MIN, BLOCK_S_MAX = 10.0, 86_400.0
#: floated per block: both when they can be told apart, else the dip alone
BOTH, DIP_ONLY = "total_field,dip", "dip"


def default_field(has_frames: bool) -> str:
    """The choice when none is asked for."""
    return REFERENCE if has_frames else FIXED


def check_choice(choice: str | None, block_s: float | None, session_id: int,
                 has_frames: bool, has_plateaus: bool) -> tuple[str, float | None]:
    """(choice, block length or None) or a one-line ProceduresInputError naming --field."""
    c = default_field(has_frames) if choice is None else choice
    if c not in FIELD_CHOICES:
        raise ProceduresInputError(
            f"--field {c!r}: expected one of {', '.join(FIELD_CHOICES)}")
    if c == REFERENCE and not has_frames:
        raise ProceduresInputError(
            f"--field reference: session {session_id} has no reference magnetometer frames; "
            "use fixed, float-plateau or float-block")
    if c == FLOAT_PLATEAU and not has_plateaus:
        raise ProceduresInputError(
            f"--field float-plateau: session {session_id} has no temperature plateaus; "
            "use float-block (blocks of run time)")
    if block_s is not None and c != FLOAT_BLOCK:
        raise ProceduresInputError(
            f"--field-block-s: only with --field float-block (the choice is {c})")
    if c == FLOAT_BLOCK:
        b = DEFAULT_BLOCK_S if block_s is None else float(block_s)
        if not (math.isfinite(b) and BLOCK_S_MIN <= b <= BLOCK_S_MAX):
            raise ProceduresInputError(
                f"--field-block-s: expected a block length from {BLOCK_S_MIN:g} to "
                f"{BLOCK_S_MAX:g} s, got {b:g}")
        return c, b
    return c, None


@dataclass(frozen=True)
class FieldPlan:
    """What the fit is given: per fit reading the told variation (nT NED, None: none) and
    the field block labels (None: no blocks), with how many readings the reference did
    not cover and how many it flagged as disturbed."""

    choice: str
    variation_nt: NDArray[np.float64] | None
    blocks: NDArray[np.int64] | None
    block_s: float | None = None
    n_uncovered: int = 0
    n_disturbed: int = 0
    #: what each block floats, when they can be told apart (else the dip alone)
    quantities: str = BOTH


def uncovered_blocks(covered: NDArray[np.bool_], host_time: NDArray[np.float64]
                     ) -> NDArray[np.int64]:
    """Block labels: 0 for covered readings, 1, 2, ... for each run (in time order) of
    consecutive uncovered ones."""
    order = np.argsort(host_time, kind="stable")
    labels = np.zeros(covered.size, dtype=np.int64)
    run, prev_uncovered = 0, False
    for k in order:
        if not covered[k]:
            if not prev_uncovered:
                run += 1
            labels[k] = run
        prev_uncovered = not covered[k]
    return labels


def plan(choice: str, block_s: float | None, host_time: NDArray[np.float64],
         plateau: NDArray[np.int64], alignment: ReferenceAlignment | None = None
         ) -> FieldPlan:
    """The FieldPlan of a choice over the fit readings (`alignment`: their
    procedures.reference_align.ReferenceAlignment, for "reference")."""
    if choice == REFERENCE:
        assert alignment is not None
        covered = alignment.covered
        var = alignment.told_variation_nt
        n_unc = int(np.count_nonzero(~covered))
        blocks = uncovered_blocks(covered, host_time) if n_unc else None
        return FieldPlan(choice, var, blocks, None, n_unc,
                         int(np.count_nonzero(alignment.disturbed)))
    if choice == FLOAT_PLATEAU:
        return FieldPlan(choice, None, np.asarray(plateau, dtype=np.int64),
                         quantities=DIP_ONLY)
    if choice == FLOAT_BLOCK:
        assert block_s is not None
        t0 = float(np.min(host_time)) if host_time.size else 0.0
        labels = np.floor((host_time - t0) / block_s).astype(np.int64)
        return FieldPlan(choice, None, labels, block_s)
    return FieldPlan(choice, None, None)


def fit_planned(fp: FieldPlan, readings: Any, reference: Any, **options: Any) -> Any:
    """calibration.fit.fit as the plan says; floated blocks float total field and dip,
    the dip alone when the blocks cannot tell the total field apart."""
    from dataclasses import replace

    from calibration.errors import NotIdentifiableError
    from calibration.fit import fit

    r = readings if fp.variation_nt is None else replace(
        readings, field_variation_nt=fp.variation_nt)
    if fp.blocks is None:
        return fit(r, reference, **options)
    if fp.quantities == DIP_ONLY:
        return fit(r, reference, field_blocks=fp.blocks, block_quantities=DIP_ONLY,
                   **options)
    try:
        return fit(r, reference, field_blocks=fp.blocks, block_quantities=BOTH, **options)
    except NotIdentifiableError:
        return fit(r, reference, field_blocks=fp.blocks, block_quantities=DIP_ONLY,
                   **options)
