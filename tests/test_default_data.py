"""The distilled default data of explore: built once from the shared videos and stills with a
held-out split by source, cached by content, the same bytes every time (a short recipe here;
the full one is what ``hwcodesign explore`` builds)."""

from __future__ import annotations

import copy
import hashlib
import json

import pytest

from hwcodesign.data import load_imglab
from hwcodesign.explore import datasets, default_data
from hwcodesign.explore.default_data import RECIPE, default_sets

SHORT = copy.deepcopy(RECIPE)
SHORT.update(limits={"video": {"max_frames": 12}}, dlib_stills=["2008_001009.jpg"], augment=1)

TRAIN_SOURCES = ("WolfgangLanger_Pexels", "2008_001009", "multi_face")
VALIDATION_SOURCES = ("single_face", "face_noface", "noface_face")


@pytest.fixture(scope="module")
def env(videos, dlib_model_path, tmp_path_factory):
    """The short recipe's environment: a fresh cache, the shared videos."""
    dlib_model_path("shape_predictor_68_face_landmarks.dat")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HWCODESIGN_CACHE", str(tmp_path_factory.mktemp("cache")))
        mp.setenv("HWCODESIGN_SHARED_DATA", str(videos.parent))
        yield mp


@pytest.fixture(scope="module")
def short_sets(env):
    return _short()


def _short():
    return default_sets(datasets.default_faces_dir(), recipe=SHORT, progress=False)


def _digest(folder):
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != "manifest.json"}


def test_the_split_is_by_source_and_every_face_is_labelled(short_sets):
    train = [s for x in short_sets.train for s in load_imglab(x)]
    valid = [s for x in short_sets.validation for s in load_imglab(x)]
    assert train and valid
    assert all(s.image_path.name.startswith(TRAIN_SOURCES) for s in train)
    assert all(s.image_path.name.startswith(VALIDATION_SOURCES) for s in valid)
    assert not any("_aug" in s.image_path.name for s in valid)  # validation is not augmented
    assert any("_aug" in s.image_path.name for s in train)
    assert all(s.landmarks.shape == (68, 2) for s in train + valid)
    counts = short_sets.manifest["counts"]
    assert counts["train_video"]["frames"] == 12
    assert sum(c["faces"] + c["augmented"] for r, c in counts.items()
               if r.startswith("train")) == len(train)
    # the three validation videos share footage: most of their faces are near-duplicates
    assert counts["validation_video"]["near_duplicates"] > 0


def test_built_once_cached_and_the_same_bytes_again(short_sets, tmp_path, monkeypatch):
    assert _short().folder == short_sets.folder
    monkeypatch.setattr(default_data, "_build", lambda *a, **k: pytest.fail("rebuilt"))
    _short()
    monkeypatch.undo()
    monkeypatch.setenv("HWCODESIGN_CACHE", str(tmp_path / "elsewhere"))
    other = _short()
    assert other.folder.name == short_sets.folder.name != ""
    assert other.folder.parent == tmp_path / "elsewhere"
    assert _digest(other.folder) == _digest(short_sets.folder)
    assert json.loads((other.folder / "manifest.json").read_text())["key"] == \
        short_sets.manifest["key"]
    assert [p.name for p in (tmp_path / "elsewhere").iterdir()] == [other.folder.name]


def test_another_recipe_or_source_is_another_key(short_sets, videos):
    changed = copy.deepcopy(SHORT)
    changed["augment"] = 0
    teacher = default_data._teacher_path("dlib-68")
    sources = default_data._sources(SHORT, videos, datasets.default_faces_dir())
    key = default_data._key(SHORT, teacher, sources)
    assert key == short_sets.manifest["key"]
    assert default_data._key(changed, teacher, sources) != key
    fewer = {**sources, "train_stills": sources["train_stills"][:-1]}
    assert default_data._key(SHORT, teacher, fewer) != key


def test_explore_data_default_is_the_distilled_set(short_sets, monkeypatch):
    monkeypatch.setattr(default_data, "RECIPE", SHORT)
    faces = datasets.load_face_sets({"train": "default", "validation": "default"},
                                    progress=False)
    assert faces.train_xmls == list(short_sets.train)
    assert faces.n_validation == sum(len(load_imglab(x)) for x in short_sets.validation)
    assert "held-out faces labelled by dlib-68" in faces.description["validation"]
