"""Fitting in a field that varies: a reference magnetometer's variation, or a total field
and dip floated per block of readings.

The expected field of reading ``n`` is ``site + w_n`` (R0, nT) with ``w_n`` the told
variation (`Readings.field_variation_nt`) plus, with blocks, the difference between the
block's floated field and the site field. Since ``raw = K C (site + w) + o``, the fit runs
on ``raw - K C w`` with ``K`` and ``C`` (alpha0) from the previous iterate: the readings
keep their attitude (and temperature) structure, so every model of `calibration.fit`
(temperature polynomials, robust losses, degree choice) applies unchanged. The variation is
a few hundred nT at most against a 50 000 nT field, so ``K C w`` converges to within
``TOL_NT`` in two or three iterations; the truth solves the iteration's equations, so the
estimate is unbiased.

Block fields are updated by Gauss-Newton steps on the whole problem's Jacobian (the
triad's and the blocks' columns), taken at the triad's conditional optimum: the step is the
one of the problem with K, o and the bench quantities profiled out. The first reading's
block is the anchor: it holds the site field (its scale is the sensitivities').
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from calibration.errors import CalibrationInputError, NotIdentifiableError
from calibration.field_model import FieldBlock, FieldModel
from calibration.kinematics import dcm
from calibration.readings import Readings
from calibration.reference import FieldReference
from calibration.result import CalibrationResult, Estimate
from calibration.thermal import Degrees
from calibration.triad_problem import make_problem

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

BLOCK_QUANTITIES = ("total_field", "dip")
TOL_NT = 1e-3  # convergence: largest change of a reading's correction, nT
MAX_ITERATIONS = 25
RANK_RTOL = 1e-9  # as calibration.fit: relative singular value of a lost direction


def parse_block_quantities(q: Iterable[str] | str) -> tuple[str, ...]:
    """Validated quantities floated per block, in BLOCK_QUANTITIES order."""
    items = [s.strip() for s in (q.split(",") if isinstance(q, str) else q) if s.strip()]
    for s in items:
        if s not in BLOCK_QUANTITIES:
            raise CalibrationInputError(
                f"block_quantities: unknown {s!r}; expected any of {', '.join(BLOCK_QUANTITIES)}"
            )
    if not items:
        raise CalibrationInputError(
            f"block_quantities: expected one or more of {', '.join(BLOCK_QUANTITIES)}"
        )
    return tuple(s for s in BLOCK_QUANTITIES if s in items)


def block_labels(labels: ArrayLike, n: int, source: str) -> tuple[IntArray, IntArray]:
    """(distinct labels, anchor first; per reading index into them) or one line."""
    lab = np.asarray(labels).reshape(-1)
    if lab.shape != (n,):
        raise CalibrationInputError(
            f"{source}: field_blocks has {lab.size} labels, expected one per reading ({n})"
        )
    if lab.dtype.kind not in "iu":
        if lab.dtype.kind == "f" and np.all(np.isfinite(lab)) and np.all(lab == np.round(lab)):
            lab = lab.astype(np.int64)
        else:
            raise CalibrationInputError(f"{source}: field_blocks: expected integer labels")
    _, first, inv = np.unique(lab, return_index=True, return_inverse=True)
    order = np.argsort(first)  # blocks in order of first appearance: the anchor is block 0
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return lab[np.sort(first)].astype(np.int64), rank[inv.reshape(-1)].astype(np.int64)


def _mag_k(res: CalibrationResult, readings: Readings) -> FloatArray:
    """The fitted magnetometer K at each reading (its temperature for a thermal model)."""
    tm = res.temperature
    if tm is not None and "magnetometer" in tm.triads:
        assert readings.temp_c is not None
        K, _ = tm.triads["magnetometer"].at(readings.temp_c)
        return K
    return np.broadcast_to(res.magnetometer.params.K, (len(readings), 3, 3))


def _case_dcm(res: CalibrationResult, readings: Readings) -> FloatArray:
    return dcm(readings.alpha + res.alpha0, readings.theta, readings.phi)


def _site(total: float, dip: float) -> FloatArray:
    return np.array([total * math.cos(dip), 0.0, total * math.sin(dip)])


def _block_variation(
    offsets: FloatArray, quantities: tuple[str, ...], block: IntArray, total: float, dip: float
) -> FloatArray:
    """R0 variation per reading of floated blocks (offsets (nb, nq) from the anchor's)."""
    nb = offsets.shape[0]
    fields = np.zeros((nb, 3))
    for b in range(1, nb):
        dt = offsets[b, quantities.index("total_field")] if "total_field" in quantities else 0.0
        dd = offsets[b, quantities.index("dip")] if "dip" in quantities else 0.0
        fields[b] = _site(total + dt, dip + dd) - _site(total, dip)
    return np.asarray(fields[block], dtype=np.float64)


def _mag_problem(res: CalibrationResult, readings: Readings, raw: FloatArray) -> tuple[Any, Any]:
    """The magnetometer's TriadProblem over ``raw`` and its parameter vector at ``res``."""
    tm = res.temperature
    if tm is not None and "magnetometer" in tm.triads:
        tri_m = tm.triads["magnetometer"]
        terms, coef = tri_m.terms, tri_m.coefficients
        assert readings.temp_c is not None
        dt: FloatArray | None = readings.temp_c - tm.t_ref_c
    else:
        terms = Degrees().terms()
        p = res.magnetometer.params
        coef = np.concatenate([p.K.ravel(), p.offset])
        dt = None
    tri = make_problem(
        "magnetometer", raw, readings, res.reference, res.free, res.alpha0, terms, dt
    )
    return tri, tri.x_of(coef, res.dip, res.alpha0)


def _block_step(
    res: CalibrationResult,
    readings: Readings,
    raw: FloatArray,
    offsets: FloatArray,
    quantities: tuple[str, ...],
    block: IntArray,
    labels: IntArray,
    source: str,
    check: bool,
) -> tuple[FloatArray, FloatArray]:
    """Gauss-Newton step of the block offsets and their covariance with the dip (first
    when the dip is free); refuses blocks that cannot be identified."""
    from calibration.fit import DEAD_RTOL, _group_names, column_scales

    tri, x = _mag_problem(res, readings, raw)
    Jx = tri.jac_readings(x)
    r = tri.res_readings(x)
    K = _mag_k(res, readings)
    C = _case_dcm(res, readings)
    total, dip = res.reference.total_nt, res.dip
    nb, nq = offsets.shape
    cols = []
    names = []
    for b in range(1, nb):
        sel = block == b
        t_b = total + (offsets[b, quantities.index("total_field")] if "total_field" in quantities
                       else 0.0)
        d_b = dip + (offsets[b, quantities.index("dip")] if "dip" in quantities else 0.0)
        for q in quantities:
            df = (
                np.array([math.cos(d_b), 0.0, math.sin(d_b)])
                if q == "total_field"
                else t_b * np.array([-math.sin(d_b), 0.0, math.cos(d_b)])
            )
            col = np.zeros((len(readings), 3))
            col[sel] = -np.einsum("nij,nj->ni", K[sel], C[sel] @ df)
            cols.append(col.ravel())
            names.append(f"{q.replace('_', ' ')} of field block {int(labels[b])}")
    Jb = np.stack(cols, axis=1)
    J = np.hstack([Jx, Jb])
    norms = np.linalg.norm(J, axis=0)
    all_names = tri.param_names() + names
    if check:
        # At each parameter's own scale, as calibration.fit.unidentified judges it.
        own = norms / np.concatenate([column_scales(tri), np.ones(len(names))])
        dead = [all_names[k] for k in np.flatnonzero(own <= DEAD_RTOL * own.max())]
        Js = J / np.where(norms > 0, norms, 1.0)
        _, s, vt = np.linalg.svd(Js, full_matrices=False)
        involved = list(dead)
        for k in np.flatnonzero(s < RANK_RTOL * s[0]):
            v = np.abs(vt[k])
            for j in np.flatnonzero(v > 0.15 * v.max()):
                if all_names[j] not in involved:
                    involved.append(all_names[j])
        if involved:
            raise NotIdentifiableError(
                f"{source}: the field blocks cannot tell apart {_group_names(involved)}; "
                "float only the dip per block, use fewer and longer blocks, or give a "
                "reference magnetometer's variation",
                tuple(involved),
            )
    Js = J / norms
    step, *_ = np.linalg.lstsq(Js, -r, rcond=None)
    step = step / norms
    dof = max(r.size - J.shape[1], 1)
    sigma2 = float(np.sum(r**2)) / dof
    cov = sigma2 * np.linalg.pinv(Js.T @ Js) / np.outer(norms, norms)
    p = tri.p
    out = np.zeros_like(offsets)
    out[1:] = step[p:].reshape(nb - 1, nq)
    dip_col = tri.n_terms + tri.bench.index("dip") if "dip" in tri.bench else -1
    keep = ([dip_col] if dip_col >= 0 else []) + list(range(p, J.shape[1]))
    return out, cov[np.ix_(keep, keep)]


def fit_in_varying_field(
    readings: Readings,
    reference: FieldReference,
    field_blocks: ArrayLike | None,
    block_quantities: Iterable[str] | str,
    source: str,
    **fit_options: Any,
) -> CalibrationResult:
    """`calibration.fit.fit` with the told variation and/or floated blocks (module doc);
    the result's ``field_model`` records which."""
    from calibration.fit import fit

    told = readings.field_variation_nt
    n = len(readings)
    w_told = np.zeros((n, 3)) if told is None else np.asarray(told, dtype=float)
    base = replace(readings, field_variation_nt=None)
    quantities: tuple[str, ...] = ()
    labels = np.zeros(1, dtype=np.int64)
    block = np.zeros(n, dtype=np.int64)
    if field_blocks is not None:
        quantities = parse_block_quantities(block_quantities)
        labels, block = block_labels(field_blocks, n, source)
        if labels.size < 2:
            field_blocks = None  # one block is the site field itself
            quantities = ()
    offsets = np.zeros((labels.size, len(quantities)))

    def run(corr: FloatArray) -> CalibrationResult:
        return fit(replace(base, mag=base.mag - corr), reference, source=source, **fit_options)

    res = run(np.zeros((n, 3)))
    corr = np.zeros((n, 3))
    cov_b = np.zeros((0, 0))
    iterations = 0
    for it in range(MAX_ITERATIONS):
        iterations = it + 1
        w = w_told + _block_variation(offsets, quantities, block, reference.total_nt, res.dip)
        v3 = np.einsum("nij,nj->ni", _case_dcm(res, base), w)
        new = np.einsum("nij,nj->ni", _mag_k(res, base), v3)
        change = float(np.abs(new - corr).max())
        corr = new
        res = run(corr)
        moved = 0.0
        if field_blocks is not None:
            step, cov_b = _block_step(
                res, base, base.mag - corr, offsets, quantities, block, labels, source,
                check=it == 0,
            )
            offsets = offsets + step
            # In nT of field: a dip step moves the field by T times it.
            scale = np.array([1.0 if q == "total_field" else reference.total_nt
                              for q in quantities])
            moved = float(np.max(np.abs(step) * scale))
        if change < TOL_NT and moved < TOL_NT:
            break
    blocks: tuple[FieldBlock, ...] = ()
    if field_blocks is not None:
        blocks = _blocks(res, offsets, quantities, block, labels, cov_b)
    model = FieldModel(
        "site" if told is None else "reference", quantities, blocks, iterations
    )
    return replace(res, field_model=model)


def _blocks(
    res: CalibrationResult,
    offsets: FloatArray,
    quantities: tuple[str, ...],
    block: IntArray,
    labels: IntArray,
    cov: FloatArray,
) -> tuple[FieldBlock, ...]:
    """Each block's field with its 1-sigma: the anchor holds the site total and the dip."""
    has_dip = "dip" in res.bench and res.bench["dip"].free
    dip_sig = res.bench["dip"].sigma if has_dip else 0.0
    off0 = 1 if has_dip else 0
    nq = len(quantities)
    out = []
    for b in range(labels.size):
        total, dip = res.reference.total_nt, res.dip
        s_t, s_d = 0.0, dip_sig
        if b > 0:
            for k, q in enumerate(quantities):
                j = off0 + (b - 1) * nq + k
                if q == "total_field":
                    total += float(offsets[b, k])
                    s_t = math.sqrt(max(float(cov[j, j]), 0.0))
                else:
                    dip += float(offsets[b, k])
                    var = float(cov[j, j]) + (
                        float(cov[0, 0]) + 2.0 * float(cov[0, j]) if has_dip else 0.0
                    )
                    s_d = math.sqrt(max(var, 0.0))
        out.append(
            FieldBlock(
                int(labels[b]), int(np.sum(block == b)), Estimate(total, s_t, "nT"),
                Estimate(dip, s_d, "rad"),
            )
        )
    return tuple(out)


def in_site_field(readings: Readings, result: CalibrationResult) -> Readings:
    """The readings as the probe would have given them in the site field: the raw
    magnetometer minus ``K C w`` (``w`` their `field_variation_nt`, ``K`` the fitted
    magnetometer at each reading's temperature, ``C`` the case attitude with the fitted
    alpha0), the correction the fit itself applies. Verifying a calibration on held-out
    readings taken in a varying field needs it: their errors against the constant site
    field would otherwise hold the variation (a 200 nT storm turns azimuths by tenths of a
    degree). Unchanged without a variation."""
    w = readings.field_variation_nt
    if w is None:
        return readings
    base = replace(readings, field_variation_nt=None)
    v3 = np.einsum("nij,nj->ni", _case_dcm(result, base), np.asarray(w, dtype=float))
    corr = np.einsum("nij,nj->ni", _mag_k(result, base), v3)
    return replace(base, mag=base.mag - corr)
