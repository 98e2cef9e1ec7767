"""``spcwarp spc import|export|info``: an SPC folder becomes a project folder and comes back out
(import -> export -> import gives the same project), ``info --json`` has the documented keys, and
bad input is one line with exit status 2."""

from __future__ import annotations

import json

import numpy as np
import pytest

from spcwarp.cli.main import main
from spcwarp.core.camera import Camera
from spcwarp.core.lmaptype import LMap
from spcwarp.core.shapemodel import ShapeModel
from spcwarp.io.catalog import Catalog, catalog_path
from spcwarp.io.lmapfile import read_lmap, write_lmap
from spcwarp.io.spc import LmkFile, LmrkList, MapFile, NomFile, PictList, SumFile
from spcwarp.io.spcconvert import camera_to_sum, lmap_to_lmk, lmap_to_map, map_to_lmap, seconds_to_utc
from spcwarp.io.spcfolder import SpcFolder, read_spc_folder, write_spc_folder
from spcwarp.io.spcreference import sum_project
from spcwarp.project.spcfiles import export_spc, import_spc
from spcwarp.project.work import project_status

RADIUS_M = 500.0


def _spc_folder(root):
    """A small SPC folder: 3 landmarks with maps (one pixel missing each), 2 images with NOM files
    (one with off-diagonal K terms and a negative K22), the lists and a SHAPE.TXT."""
    rng = np.random.default_rng(1)
    folder = SpcFolder()
    for k in range(3):
        u3 = np.array([1.0, 0.2 * k, 0.1])
        u3 /= np.linalg.norm(u3)
        u1 = np.cross([0.0, 0.0, 1.0], u3)
        u1 /= np.linalg.norm(u1)
        q, n = 3, 7
        valid = np.ones((n, n), bool)
        valid[0, 0] = False
        lm = LMap(center=RADIUS_M * u3, axes=[u1, np.cross(u3, u1), u3], scale=5.0, half_size=q,
                  heights=np.where(valid, 2.0 * rng.normal(size=(n, n)), 0.0),
                  albedo=np.where(valid, 1.0 + 0.1 * rng.normal(size=(n, n)), 1.0), valid=valid,
                  name=f"AA{k + 1:04d}")  # fmt: skip
        m = lmap_to_map(lm)
        lmk = lmap_to_lmk(map_to_lmap(m, name=lm.name))
        lmk.sigkm, lmk.rmslmk = 1e-3, 2e-3
        lmk.overlaps = [(f"AA{(k + 1) % 3 + 1:04d}", (0.5, 12.0, 1.0))]
        folder.maps[lm.name], folder.lmks[lm.name] = m, lmk
    for i in range(2):
        cam = Camera.look_at([3000.0, 300.0 * i, 200.0], [0.0, 0.0, 0.0], focal_length=0.1, pixel_pitch=1e-5,
                             width=64, height=48)  # fmt: skip
        s = camera_to_sum(cam, name=f"P{i:04d}", utc=seconds_to_utc(100.0 * i), sz=[0.6, 0.8, 0.0],
                          sigma_vso_km=(0.01, 0.02, 0.03), sigma_ptg_rad=(1e-3, 2e-3, 3e-3))  # fmt: skip
        if i == 1:
            s.kmat = (100.0, 0.5, 0.0, -0.3, -100.0, 0.0)
        for lmk in folder.lmks.values():
            px, ln = (round(float(v), 2) for v in sum_project(s, [lmk.vlm])[0])
            s.landmarks.append((lmk.name, px, ln))
            lmk.pictures.append((s.name, px, ln))
        s.limbs.append(("AA0001", 10.0, 11.0, 0.05))
        folder.sums[s.name] = s
        folder.noms[s.name] = NomFile(name=s.name, scobj=tuple(1.001 * np.array(s.scobj)), cx=s.cx, cy=s.cy,
                                      cz=s.cz, velocity=(1.0, 0.0, 0.0), sigma_vso=(0.1, 0.1, 0.1),
                                      sigma_ptg=(0.01, 0.01, 0.01))  # fmt: skip
    folder.pictlist = PictList([(" ", n) for n in folder.sums])
    folder.lmrklist = LmrkList(list(folder.lmks))
    folder.shape = ShapeModel.ellipsoid(3, 0.5, 0.5, 0.5, unit="km")
    root.mkdir(parents=True)
    write_spc_folder(folder, root)
    return root


@pytest.fixture()
def spcdir(tmp_path):
    return _spc_folder(tmp_path / "SPC")


def _project(work):
    with Catalog.open(catalog_path(work)) as cat:
        images = [(r.name, r.time_s, r.camera.to_dict(), r.nominal_camera.to_dict(), r.sigma_position_m,
                   r.sigma_pointing_rad) for r in cat.images()]  # fmt: skip
        lms = cat.landmarks()
        landmarks = [(r.name, r.center.tolist(), r.position.tolist(), r.scale, r.half_size) for r in lms]
        obs = cat.observations()
        maps = {r.name: read_lmap(work / r.map_file) for r in lms}
    return images, landmarks, obs, maps


def test_import_makes_a_project_that_status_accepts(spcdir, tmp_path):
    out = import_spc(spcdir, tmp_path / "W")
    assert (out["images"], out["landmarks"], out["observations"], out["shape"]) == (2, 3, 6, True)
    st = project_status(tmp_path / "W")
    assert (st["images"], st["landmarks"], st["observations"], st["observation_rounds"]) == (2, 3, 6, [0])
    images, landmarks, obs, maps = _project(tmp_path / "W")
    s = SumFile.read(spcdir / "SUMFILES/P0000.SUM")
    nom = NomFile.read(spcdir / "NOMINALS/P0000.NOM")
    cam = Camera.from_dict(images[0][2])
    assert np.array_equal(cam.position, -1000.0 * np.array(s.scobj))
    assert np.array_equal(Camera.from_dict(images[0][3]).position, -1000.0 * np.array(nom.scobj))  # a priori
    assert images[0][4] == pytest.approx(100.0)  # NOM SIGMA_VSO 0.1 km, RMS over the axes, m
    # observations: the SUMFILE rows, 1-based -> continuous (minus half a pixel)
    row = s.landmarks[0]
    k = [
        i
        for i, (lid, iid) in enumerate(zip(obs.landmark_id, obs.image_id, strict=True))
        if lid == 1 and iid == 1
    ]
    assert obs.measured[k[0]].tolist() == [row[1] - 0.5, row[2] - 0.5]
    # the landmark's L-map is the MAP's geometry, its position the LMK's VLM
    m = MapFile.read(spcdir / "MAPFILES/AA0001.MAP")
    lmk = LmkFile.read(spcdir / "LMKFILES/AA0001.LMK")
    assert landmarks[0][2] == (1000.0 * np.array(lmk.vlm)).tolist()
    lm = maps["AA0001"]
    p = 1000.0 * m.positions()
    assert np.abs(lm.heights_to_points().transpose(1, 0, 2) - p)[~m.missing].max() < 1e-6 * lm.extent
    assert (tmp_path / "W/start_shape.ply").is_file()


def test_import_export_import_is_the_same_project(spcdir, tmp_path):
    import_spc(spcdir, tmp_path / "W1")
    out = export_spc(tmp_path / "W1", tmp_path / "OUT")
    assert out["maps_kept"] == 3 and out["maps_written"] == 0
    import_spc(tmp_path / "OUT", tmp_path / "W2")
    a, b = _project(tmp_path / "W1"), _project(tmp_path / "W2")
    assert a[0] == b[0] and a[1] == b[1]
    assert np.array_equal(a[2].measured, b[2].measured) and np.array_equal(a[2].image_id, b[2].image_id)
    for name in a[3]:
        for key in ("heights", "albedo", "valid", "center", "axes"):
            assert np.array_equal(getattr(a[3][name], key), getattr(b[3][name], key)), (name, key)
    # the exported files are the imported ones, byte for byte (they were written by this project)
    src = sorted(p.relative_to(spcdir) for p in spcdir.rglob("*") if p.is_file())
    for rel in src:
        assert (tmp_path / "OUT" / rel).read_bytes() == (spcdir / rel).read_bytes(), rel


def test_export_writes_the_changed_state(spcdir, tmp_path):
    work = tmp_path / "W"
    import_spc(spcdir, work)
    with Catalog.open(catalog_path(work)) as cat:
        rec = cat.images()[0]
        lm_rec = cat.landmarks()[1]
        moved = Camera(rec.camera.position + [5.0, -3.0, 1.0], rec.camera.axes, rec.camera.focal_length,
                       rec.camera.pixel_pitch, rec.camera.width, rec.camera.height, rec.camera.principal_point)  # fmt: skip
        cat.update_cameras({rec.id: moved}, round=1)
        cat.set_landmark_positions([lm_rec.id], np.array([lm_rec.position + [1.0, 2.0, 3.0]]), round=1)
    lm = read_lmap(work / lm_rec.map_file)
    changed = lm.replace(heights=lm.heights + 1.25)
    write_lmap(work / lm_rec.map_file, changed)
    out = export_spc(work, tmp_path / "OUT")
    assert out["maps_kept"] == 2 and out["maps_written"] == 1
    s = SumFile.read(tmp_path / "OUT/SUMFILES" / f"{rec.name}.SUM")
    assert np.allclose(np.array(s.scobj) * -1000.0, moved.position, rtol=0, atol=1e-9)
    assert s.landmarks == SumFile.read(spcdir / "SUMFILES" / f"{rec.name}.SUM").landmarks
    lmk = LmkFile.read(tmp_path / "OUT/LMKFILES" / f"{lm_rec.name}.LMK")
    assert np.allclose(1000.0 * np.array(lmk.vlm), lm_rec.position + [1.0, 2.0, 3.0], rtol=0, atol=1e-9)
    back = map_to_lmap(MapFile.read(tmp_path / "OUT/MAPFILES" / f"{lm_rec.name}.MAP"))
    step = float(np.abs(changed.heights).max()) / 30000.0
    assert np.abs(back.heights - changed.heights)[changed.valid].max() <= step
    unchanged = read_spc_folder(tmp_path / "OUT").maps["AA0001"]
    assert unchanged.to_bytes() == (spcdir / "MAPFILES/AA0001.MAP").read_bytes()


def test_cli_round_trip_and_info_json(spcdir, tmp_path, capsys):
    work, out = tmp_path / "W", tmp_path / "OUT"
    assert main(["spc", "import", str(spcdir), str(work), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["landmarks"] == 3
    assert main(["project", "status", str(work), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["images"] == 2
    assert main(["spc", "export", str(work), str(out)]) == 0
    capsys.readouterr()
    assert main(["spc", "info", str(out / "MAPFILES/AA0002.MAP"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert set(info) == {"kind", "q", "scale_km", "v_km", "ux", "uy", "uz", "hscale", "heights_km", "albedo"}
    assert info["heights_km"][0][0] is None and len(info["albedo"]) == 7
    assert main(["spc", "info", str(out / "SUMFILES/P0001.SUM"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["kind"] == "sum" and info["kmat"] == [100.0, 0.5, 0.0, -0.3, -100.0, 0.0]
    assert [r[0] for r in info["landmarks"]] == ["AA0001", "AA0002", "AA0003"]
    assert main(["spc", "info", str(out / "LMKFILES/AA0001.LMK")]) == 0
    assert "kind: lmk" in capsys.readouterr().out


def test_cli_bad_input_is_exit_2(spcdir, tmp_path, capsys):
    bad = tmp_path / "BAD.SUM"
    bad.write_text("P0001\n2020 JAN 01 00:00:00.000\n  64  48  0  255\n  0.1D+03  0.3D+02\n")
    assert main(["spc", "info", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("spcwarp: error:") and f"{bad}:4: MMFL, CTR: 3 numbers expected" in err
    assert len(err.splitlines()) == 1
    assert main(["spc", "import", str(tmp_path / "nowhere"), str(tmp_path / "W")]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert main(["spc", "import", str(spcdir), str(tmp_path / "W")]) == 0
    assert main(["spc", "import", str(spcdir), str(tmp_path / "W")]) == 2  # exists
    assert "--overwrite" in capsys.readouterr().err
    assert main(["spc", "import", str(spcdir), str(tmp_path / "W"), "--overwrite"]) == 0
    assert main(["spc", "export", str(tmp_path / "W"), str(spcdir)]) == 2  # a folder that is not ours
    assert main(["spc", "export", str(tmp_path / "W"), str(tmp_path / "OUT")]) == 0
    assert main(["spc", "export", str(tmp_path / "W"), str(tmp_path / "OUT")]) == 2
    assert main(["spc", "export", str(tmp_path / "W"), str(tmp_path / "OUT"), "--overwrite"]) == 0
    assert main(["spc", "export", str(tmp_path / "nowhere"), str(tmp_path / "OUT2")]) == 2
    (spcdir / "MAPFILES/AA0002.MAP").write_bytes(b"UNUSED" * 5)
    assert main(["spc", "import", str(spcdir), str(tmp_path / "W3")]) == 2
    assert "AA0002.MAP: a MAP file has a 72-byte header" in capsys.readouterr().err
    assert not (tmp_path / "W3").exists()


def test_catalog_cameras_put_the_landmarks_on_their_sumfile_rows(spcdir, tmp_path):
    import_spc(spcdir, tmp_path / "W")
    with Catalog.open(catalog_path(tmp_path / "W")) as cat:
        recs = {r.id: r for r in cat.images()}
        lms = {r.id: r for r in cat.landmarks()}
        obs = cat.observations(0)
    for lid, iid, measured in zip(obs.landmark_id, obs.image_id, obs.measured, strict=True):
        predicted = recs[int(iid)].camera.project(lms[int(lid)].position[None])[0, :2]
        assert np.abs(predicted - measured).max() <= 0.005 + 1e-6  # the rows have two decimals


def test_export_of_a_project_made_from_a_campaign(tmp_path):
    from spcwarp.io.catalog import ImageRecord
    from spcwarp.io.images import ImageMeta, write_image

    images = tmp_path / "images"
    images.mkdir()
    cams, records = [], []
    for i in range(2):
        cam = Camera.look_at([2000.0, 100.0 * i, 0.0], [0.0, 0.0, 0.0], focal_length=0.05, pixel_pitch=1e-5,
                             width=16, height=12)  # fmt: skip
        meta = ImageMeta(name=f"Camera_{i:04d}", time_s=60.0 * i, camera=cam, sun_direction=[0.0, 0.6, 0.8],
                         sigma_position_m=20.0, sigma_pointing_rad=1e-3)  # fmt: skip
        write_image(images / f"{meta.name}.png", np.zeros((12, 16), np.uint16), meta)
        cams.append(cam)
        records.append(ImageRecord.from_meta(meta, file=f"{meta.name}.png", sigma_position_m=20.0,
                                             sigma_pointing_rad=1e-3))  # fmt: skip
    (tmp_path / "W").mkdir()
    with Catalog.create(catalog_path(tmp_path / "W"), {"images_dir": str(images), "unit": "m"}) as cat:
        cat.add_images(records)  # what spcwarp project init records
    out = export_spc(tmp_path / "W", tmp_path / "OUT")
    assert out["images"] == 2 and out["landmarks"] == 0
    spc = read_spc_folder(tmp_path / "OUT")
    assert sorted(spc.sums) == ["Camera_0000", "Camera_0001"] and not spc.noms
    s = spc.sums["Camera_0001"]
    assert s.utc == seconds_to_utc(60.0) and s.sz == (0.0, 0.6, 0.8)
    assert np.allclose(-1000.0 * np.array(s.scobj), cams[1].position, rtol=0, atol=1e-9)
    assert s.sigma_vso == (0.02, 0.02, 0.02) and s.ctr == (8.5, 6.5)
    assert spc.pictlist.names == ["Camera_0000", "Camera_0001"]
