"""The data the project carries: a bare clone (no ``../shared``) explores on dlib's example
faces from ``models/dlib_faces``; the shared folder and the variables stay overrides."""

from __future__ import annotations

import filecmp
from pathlib import Path

import pytest

from hwcodesign.errors import DatasetError
from hwcodesign.explore import datasets, default_data
from hwcodesign.resources import bundled

REPO = Path(__file__).resolve().parent.parent


def _bare(monkeypatch, tmp_path) -> None:
    """As in a clone with nothing beside it: no variables, no ../shared."""
    for var in ("HWCODESIGN_DATA", "HWCODESIGN_SHARED_DATA"):
        monkeypatch.delenv(var, raising=False)
    for module in (datasets, default_data):
        monkeypatch.setattr(module, "__file__", str(tmp_path / "clone" / "hwcodesign" / "x.py"))


def test_the_bundled_faces_are_installed_with_their_licence():
    folder = bundled("models") / "dlib_faces"
    assert folder == datasets.bundled_faces_dir()
    for name in ("training_with_face_landmarks.xml", "testing_with_face_landmarks.xml",
                 "LICENSE-dlib.txt", "README.md", "2008_002506.jpg"):
        assert (folder / name).is_file(), name
    assert "Boost Software License" in (folder / "LICENSE-dlib.txt").read_text()


def test_the_bundled_faces_are_the_shared_ones(shared_data):
    shared = shared_data / "dlib_faces"
    names = sorted(p.name for p in shared.iterdir())
    ours = REPO / "models" / "dlib_faces"
    match, mismatch, errors = filecmp.cmpfiles(shared, ours, names, shallow=False)
    assert (mismatch, errors) == ([], []) and match == names


def test_a_bare_clone_explores_on_the_bundled_faces(monkeypatch, tmp_path):
    _bare(monkeypatch, tmp_path)
    assert datasets.default_faces_dir() == datasets.bundled_faces_dir()
    assert default_data.videos_dir() is None
    assert default_data.default_sets(datasets.default_faces_dir()) is None
    faces = datasets.load_face_sets({"train": "default", "validation": "default"})
    assert (len(faces.train), faces.n_validation) == (18, 25)
    assert "bundled stills" in faces.description["train"]


def test_the_variables_are_overrides_that_must_hold_the_faces(monkeypatch, tmp_path,
                                                               dlib_faces):
    _bare(monkeypatch, tmp_path)
    monkeypatch.setenv("HWCODESIGN_DATA", str(dlib_faces.parent))
    assert datasets.default_faces_dir() == dlib_faces
    monkeypatch.setenv("HWCODESIGN_DATA", str(tmp_path / "nowhere"))
    with pytest.raises(DatasetError, match=r"nowhere.*\$HWCODESIGN_DATA"):
        datasets.default_faces_dir()
