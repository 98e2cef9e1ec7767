"""SHADR table units (``--field-unit``), Bouguer maps inside the Brillouin sphere, and the paper's Fig. 10 on
Eros (NEAR15A minus the homogeneous GTM, degrees 2-6 on a 16 km sphere) through the CLI."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from spcwarp.cli.main import main
from spcwarp.core.errors import InputFileError
from spcwarp.core.shapemodel import ShapeModel
from spcwarp.gravity.constants import G
from spcwarp.gravity.harmonics import mesh_volume
from spcwarp.io.icq import read_icq, write_icq
from spcwarp.io.shadr import read_shadr

FIG10_RANGE = (-2.37, 0.94)
"""Gaskell et al. (2008), Fig. 10 (right): Bouguer anomalies of the Eros GTM, mGal."""


@pytest.fixture
def vesta_table(shared_data):
    return shared_data / "vesta" / "basilisk_VESTA20H.txt"


def _run(capsys, *args):
    rc = main([str(a) for a in args])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_si_table_read_in_metres(vesta_table):
    field = read_shadr(vesta_table, unit="m")
    assert field.ref_radius == 265e3 and field.gm == pytest.approx(17.288244969e9)  # Vesta: GM 17.29 km^3/s^2
    assert field.degree == 20


def test_si_table_read_as_km_is_refused(vesta_table):
    with pytest.raises(InputFileError, match=r"basilisk_VESTA20H.txt:1: .*escape speed.*--field-unit"):
        read_shadr(vesta_table)  # default km (PDS)
    # in metres but checked against a shape 1000 times too large: refused by its radius and density
    with pytest.raises(InputFileError, match="not within a factor 10 of the shape's largest radius"):
        read_shadr(vesta_table, unit="m", body_radius=286e6)
    with pytest.raises(InputFileError, match="bulk density"):
        read_shadr(vesta_table, unit="m", body_volume=7.5e16 * 1e9)
    assert read_shadr(vesta_table, unit="m", body_radius=286e3, body_volume=7.5e16).degree == 20


def test_km_table_read_as_metres_is_refused_against_the_shape(shared_data):
    table = shared_data / "eros" / "sbgat_433ErosExterior_NEAR15A_SH.dat"
    assert read_shadr(table, body_radius=17.6e3, body_volume=2.5e12).gm == pytest.approx(4.46275472e5)
    with pytest.raises(InputFileError, match="not within a factor 10"):
        read_shadr(table, unit="m", body_radius=17.6e3)


def test_cli_field_unit(tmp_path, capsys, vesta_table):
    shape = ShapeModel.ellipsoid(8, 286.0, 279.0, 223.0, unit="km")  # a Vesta-sized ellipsoid
    icq = tmp_path / "vesta.icq"
    write_icq(shape, icq)
    density = 17.288244969e9 / (G * mesh_volume(shape.distinct_vertices()[0], shape.triangles()) * 1e9)
    common = ["gravity", "bouguer", icq, "--density", density, "--field", vesta_table, "--radius", 300]
    rc, out, err = _run(capsys, *common, "--out", tmp_path / "km", "--degree", 4)
    assert rc == 2 and err.count("\n") == 1 and "--field-unit" in err, err
    assert not (tmp_path / "km").exists()
    rc, out, err = _run(
        capsys, *common, "--out", tmp_path / "m", "--degree", 4, "--field-unit", "m", "--step", 30, "--json"
    )
    assert rc == 0, err
    summary = json.loads(out)
    assert summary["field_unit"] == "m" and summary["GM_measured"] == pytest.approx(17.288244969e9)
    assert summary["GM_model"] == pytest.approx(summary["GM_measured"], rel=1e-9)
    assert summary["warnings"] == [] and summary["inside_brillouin"] is False


@pytest.fixture
def eros(shared_data):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        shape = read_icq(
            shared_data / "eros" / "DERIVED_eros_gaskell_q64_ICQ_from_vertex_order.txt", unit="km"
        )
    return shared_data / "eros" / "DERIVED_eros_gaskell_q64_ICQ_from_vertex_order.txt", shape


def test_fig10_eros_bouguer_range_through_the_cli(tmp_path, capsys, shared_data, eros):
    path, shape = eros
    table = shared_data / "eros" / "sbgat_433ErosExterior_NEAR15A_SH.dat"
    # the paper's homogeneous Eros: the density that gives the measured GM with the GTM's volume
    volume = mesh_volume(shape.distinct_vertices()[0], shape.triangles()) * 1e9
    density = read_shadr(table).gm / (G * volume)
    assert density == pytest.approx(2670.0, rel=2e-3)
    common = ["gravity", "bouguer", path, "--density", density, "--field", table, "--radius", 16]
    common += ["--degree", 6, "--min-degree", 2, "--step", 2]
    # 16 km is inside the 17.6 km Brillouin sphere: refused unless asked for
    rc, out, err = _run(capsys, *common, "--out", tmp_path / "no")
    assert rc == 2 and "--allow-inside-brillouin" in err and err.count("\n") == 1
    rc, out, err = _run(capsys, *common, "--out", tmp_path / "fig10", "--allow-inside-brillouin", "--json")
    assert rc == 0, err
    assert "warning" in err and "Brillouin" in err
    summary = json.loads(out)
    assert summary == json.loads((tmp_path / "fig10" / "summary.json").read_text())
    assert summary["inside_brillouin"] is True and len(summary["warnings"]) == 1
    assert "Brillouin" in summary["warnings"][0]
    lo, hi = summary["anomaly_min_mgal"], summary["anomaly_max_mgal"]
    span = FIG10_RANGE[1] - FIG10_RANGE[0]
    # within 3 % of the paper's range: the span, and each end to 3 % of the span
    assert abs((hi - lo) - span) <= 0.03 * span
    assert abs(lo - FIG10_RANGE[0]) <= 0.03 * span and abs(hi - FIG10_RANGE[1]) <= 0.03 * span
    rows = np.loadtxt(tmp_path / "fig10" / "anomaly.csv", delimiter=",", skiprows=1)
    assert rows[:, 4].min() == pytest.approx(lo, abs=1e-8)
