"""Spherical-harmonic benchmarks: coefficients of a homogeneous ICQ model and field evaluation.

Cases (full run; ``quick`` in brackets):

- ``harmonics.coefficients``: :func:`spcwarp.gravity.harmonics.mesh_coefficients` of an ICQ ellipsoid,
  q = 64 and 256 [16], degree N = 16 and 32 [8], with the default ``rule="auto"`` and (q = 64 [16]
  only: it costs ~(N/2 + 1)^2 rule points per triangle) ``rule="exact"``. Throughput in
  triangle-harmonics per second (12 q^2 triangles x (N + 1)(N + 2) / 2 coefficients per call). The
  device's default kernel (``kernel="auto"``: register-chunked on CUDA, column walk on CPU) is timed,
  and on CUDA also the column kernel, so the two can be compared.
  Baseline, same run, for the exact rule: the float64 numpy reference of the same formula and rule
  (:func:`spcwarp.gravity.harmonics.mesh_coefficients_reference`) on a q = 8 [4] model, same degree; the ratio
  is of triangle-harmonics per second (per-triangle work does not depend on q).
- ``harmonics.evaluate``: :func:`spcwarp.gravity.harmonics.evaluate_field` (potential and acceleration) at
  10,000 [500] points, degree 16 and 32 [8]; point-coefficients per second. Baseline, same run: the
  numpy reference :func:`spcwarp.gravity.harmonics.evaluate_field_reference` at the same points.

No hardware limit is quoted: the kernels are float64 arithmetic-bound with small, cache-resident data.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from spcwarp.bench.runner import record, time_call
from spcwarp.core.harmonicfield import HarmonicField
from spcwarp.core.shapemodel import ShapeModel
from spcwarp.gravity import harmonics as h
from spcwarp.gravity import reference as gref


def _shape(q: int) -> ShapeModel:
    return ShapeModel.ellipsoid(q, 1.5, 1.0, 0.8)


def _coefficient_records(device: str, quick: bool) -> list[dict]:
    qs = [16] if quick else [64, 256]
    degrees = [8] if quick else [16, 32]
    exact_q = qs[0]
    base_q = 4 if quick else 8
    # the default kernel of the device, and on CUDA the other one for comparison
    cases = [("auto", "auto"), ("exact", "auto")]
    if wp.get_device(device).is_cuda:
        cases += [("auto", "column"), ("exact", "column")]
    out = []
    # compile the kernels outside the timings
    for _, kernel in cases:
        h.mesh_coefficients(_shape(2), 2, ref_radius=1.5, device=device, kernel=kernel)
    for degree in degrees:
        base = _shape(base_q)
        t_ref = time_call(
            lambda b=base, n=degree: gref.mesh_coefficients_reference(b, n, ref_radius=1.5),
            "cpu",
            repeats=1,
            warmup=0,
        )
        base_thr = base.n_triangles * h.n_coefficients(degree) / t_ref.seconds
        for q in qs:
            shape = _shape(q)
            work = shape.n_triangles * h.n_coefficients(degree)
            for rule, kernel in cases:
                if rule == "exact" and q != exact_q:
                    continue
                timing = time_call(
                    lambda s=shape, n=degree, r=rule, k=kernel: h.mesh_coefficients(
                        s, n, ref_radius=1.5, device=device, rule=r, kernel=k
                    ),
                    device,
                    repeats=3,
                    warmup=0,
                    max_seconds=30.0,
                )
                extra = {"rule": rule, "kernel": kernel}
                if rule == "exact":
                    extra["rule_points_per_triangle"] = (degree // 2 + 1) ** 2
                out.append(
                    record(
                        "harmonics.coefficients",
                        device,
                        sizes={"q": q, "degree": degree, "triangles": shape.n_triangles},
                        timing=timing,
                        work=work,
                        unit="triangle-harmonics/s",
                        baseline=(
                            f"numpy float64 reference, exact rule, q = {base_q}, same degree (cpu)"
                            if rule == "exact"
                            else None
                        ),
                        baseline_throughput=base_thr if rule == "exact" else None,
                        extra=extra,
                    )
                )
    return out


def _evaluate_records(device: str, quick: bool) -> list[dict]:
    n_points = 500 if quick else 10_000
    degrees = [8] if quick else [16, 32]
    rng = np.random.default_rng(0)
    d = rng.normal(size=(n_points, 3))
    pts = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(2.0, 3.0, size=(n_points, 1)) * 1000.0
    out = []
    for degree in degrees:
        n = np.arange(degree + 1)[:, None]
        c = np.tril(rng.normal(size=(degree + 1, degree + 1)) * 0.3**n)
        s = np.tril(rng.normal(size=(degree + 1, degree + 1)) * 0.3**n)
        c[0, 0] = 1.0
        field = HarmonicField(gm=1e6, ref_radius=1000.0, C=c, S=s)
        work = n_points * h.n_coefficients(degree)
        t_ref = time_call(lambda f=field: gref.evaluate_field_reference(f, pts), "cpu", repeats=3)
        timing = time_call(lambda f=field: h.evaluate_field(f, pts, device=device), device, repeats=5)
        out.append(
            record(
                "harmonics.evaluate",
                device,
                sizes={"points": n_points, "degree": degree},
                timing=timing,
                work=work,
                unit="point-coefficients/s",
                baseline="numpy float64 reference, same points (cpu)",
                baseline_throughput=work / t_ref.seconds,
            )
        )
    return out


def run(device: str, *, quick: bool) -> list[dict]:
    """Benchmark records of the harmonics stage on ``device`` (see the module docstring)."""
    return _coefficient_records(device, quick) + _evaluate_records(device, quick)
