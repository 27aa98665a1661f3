"""The README's demo pictures show today's demo: docs/demo_frames.json records what each picture
shows and its SHA-256 (written by `make docs-images`); a headless run of the demo to the
picture's time reproduces that state, and the committed picture is the one recorded.  The slow
test renders the pictures again and compares them with the committed ones pixel by pixel."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from experiments.docs_images import DOCS_DIR, PICTURES, SIDECAR, demo_states, frame_record

FIX = "the README's pictures are stale: `make docs-images` redraws them"


def _sidecar() -> dict:
    return json.loads((DOCS_DIR / SIDECAR).read_text(encoding="utf-8"))


def _close(a, b, tol: float = 1e-3) -> bool:
    if isinstance(a, (list, float, int)) and isinstance(b, (list, float, int)):
        return bool(np.allclose(np.asarray(a, float), np.asarray(b, float), atol=tol, rtol=0))
    return a == b


def _same_state(got: dict, want: dict) -> list:
    return [k for k in got if not _close(got[k], want.get(k))]


def test_each_committed_picture_is_the_one_its_record_describes():
    doc = _sidecar()
    assert sorted(doc["pictures"]) == sorted(name for name, _ in PICTURES)
    from PIL import Image

    for name, rec in doc["pictures"].items():
        data = (DOCS_DIR / name).read_bytes()
        assert hashlib.sha256(data).hexdigest() == rec["sha256"], f"{name}: {FIX}"
        with Image.open(DOCS_DIR / name) as im:
            assert list(im.size) == doc["size"]


def test_the_demo_still_reaches_the_state_of_the_first_picture():
    name, t = PICTURES[0]
    want = _sidecar()["pictures"][name]
    got = frame_record(demo_states([t])[t])  # headless, to the picture's time only
    assert _same_state(got, want) == [], (f"{name}: {FIX}", got, want)


@pytest.mark.slow
def test_the_pictures_drawn_again_match_the_committed_ones(tmp_path):
    from PIL import Image

    from experiments.docs_images import make_docs_images
    from sim.render import RenderUnavailable, check_egl

    try:
        check_egl()
    except RenderUnavailable as exc:
        pytest.skip(str(exc))
    doc = make_docs_images(tmp_path)
    committed = _sidecar()
    for name, rec in doc["pictures"].items():
        want = {k: v for k, v in committed["pictures"][name].items() if k != "sha256"}
        got = {k: v for k, v in rec.items() if k != "sha256"}
        assert _same_state(got, want) == [], (f"{name}: {FIX}", got, want)
        a = np.asarray(Image.open(tmp_path / name).convert("RGB"), int)
        b = np.asarray(Image.open(DOCS_DIR / name).convert("RGB"), int)
        assert a.shape == b.shape
        # llvmpipe versions differ in the last bits of shading and in edge pixels: the pictures
        # match when hardly any pixel differs by more than a faint shade.
        far = np.mean(np.abs(a - b).max(axis=-1) > 40)
        assert far < 0.01, (name, far, FIX)
