"""The JSON Schemas in docs/schemas describe what spcwarp writes: a rendered campaign's sidecars and
manifest and an L-map file's header validate, and the schemas reject broken documents."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

jsonschema = pytest.importorskip("jsonschema")

ROOT = Path(__file__).resolve().parents[1]
SCHEMAS = ROOT / "docs" / "schemas"


def _validator(name):
    schema = json.loads((SCHEMAS / name).read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    from spcwarp.cli.main import main

    d = tmp_path_factory.mktemp("schemas")
    scene = d / "p.usda"
    assert (
        main(
            [
                "scene",
                "make",
                "terrain",
                "--out",
                str(scene),
                "--size",
                "30",
                "--resolution",
                "1",
                "--images",
                "3",
                "--image-size",
                "32x32",
                "--gsd",
                "1",
            ]
        )
        == 0
    )
    assert main(["render", str(scene), "--out", str(d / "r"), "--quiet"]) == 0
    assert (
        main(
            [
                "lmap",
                "build",
                "--scene",
                str(scene),
                "--images",
                str(d / "r"),
                "--center",
                "0,0,0",
                "--half-size",
                "6",
                "--out",
                str(d / "m.npz"),
            ]
        )
        == 0
    )
    sidecars = [json.loads(p.read_text()) for p in sorted((d / "r").glob("*.json"))]
    sidecars = [s for s in sidecars if s.get("format") == "spcwarp-image"]
    manifest = json.loads((d / "r" / "manifest.json").read_text())
    with np.load(d / "m.npz", allow_pickle=False) as z:
        header = json.loads(str(z["header"]))
    return sidecars, manifest, header


def test_written_documents_validate(written):
    sidecars, manifest, header = written
    side = _validator("image-sidecar.schema.json")
    assert len(sidecars) == 3
    for doc in sidecars:
        side.validate(doc)
    _validator("render-manifest.schema.json").validate(manifest)
    _validator("lmap-header.schema.json").validate(header)


def test_schemas_reject_broken_documents(written):
    sidecars, manifest, header = written
    side = _validator("image-sidecar.schema.json")
    man = _validator("render-manifest.schema.json")
    head = _validator("lmap-header.schema.json")
    cases = []
    d = copy.deepcopy(sidecars[0])
    d["format"] = "something-else"
    cases.append((side, d))
    d = copy.deepcopy(sidecars[0])
    del d["meta"]["camera"]["axes"]
    cases.append((side, d))
    d = copy.deepcopy(sidecars[0])
    d["image"] = "../outside.png"
    cases.append((side, d))
    d = copy.deepcopy(manifest)
    del d["frames"]
    cases.append((man, d))
    d = copy.deepcopy(manifest)
    d["scene_sha256"] = "not-a-digest"
    cases.append((man, d))
    d = copy.deepcopy(header)
    d["half_size"] = 0
    cases.append((head, d))
    d = copy.deepcopy(header)
    d["axes"] = d["axes"][:2]
    cases.append((head, d))
    for validator, doc in cases:
        assert not validator.is_valid(doc)
