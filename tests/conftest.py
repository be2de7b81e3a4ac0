"""Shared pytest fixtures for the whole test suite.

SHARED FILE: fixtures used by several test modules live here; extend it, keep it light
(no heavy imports at module level).

* ``shared_data``: the shared test-data folder, ``$HWCODESIGN_SHARED_DATA`` if set, else
  ``<repo root>/../shared/data``; tests using it are skipped when it is absent.
* ``dlib_faces``: ``shared_data / "dlib_faces"`` (dlib's example faces and imglab XML files),
  or the copy the project carries (``models/dlib_faces``) when the shared folder is absent.
* ``dlib_model_path``: a factory, ``dlib_model_path("shape_predictor_68_face_landmarks.dat")``,
  returning a model file of the installed ``face_recognition_models`` package (found without
  importing it); the test is skipped when the package or the file is missing.

* ``postgres_cluster``: a throw-away PostgreSQL cluster for the whole session
  (:mod:`pg_cluster`: ``pg_config --bindir``'s initdb and pg_ctl, as ``postgres`` when run as
  root, a temporary folder, a Unix socket); stopped and removed at the end.  Under CI a
  cluster that cannot start fails the test; elsewhere the test is skipped with the reason.
* ``postgres_db``: a fresh database on that cluster for one test; its SQLAlchemy URL.

Under ``CI`` (``.ci/run`` sets ``CI=true``) every reference the tests compare against must be
present (``pytest_sessionstart`` refuses to start otherwise, naming what is missing), and a test
that skips anyway fails the run, unless it is on the reasoned list :data:`CI_ALLOWED_SKIPS`.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The shared test-data folder (skips the test when it does not exist)."""
    env = os.environ.get("HWCODESIGN_SHARED_DATA")
    root = Path(env) if env else REPO_ROOT.parent / "shared" / "data"
    if not root.is_dir():
        how = "HWCODESIGN_SHARED_DATA" if env else "default location; set HWCODESIGN_SHARED_DATA"
        pytest.skip(f"shared test data folder not found: {root} ({how})")
    return root


@pytest.fixture(scope="session")
def videos(shared_data) -> Path:
    """The shared face videos (``../shared/data/videos``; skips when they are missing)."""
    folder = shared_data / "videos"
    if not folder.is_dir():
        pytest.skip(f"shared videos not found: {folder}")
    return folder


@pytest.fixture(scope="session")
def dlib_faces() -> Path:
    """dlib's example face images and imglab XML files: the shared folder's, else the bundled
    copy (a bare clone)."""
    env = os.environ.get("HWCODESIGN_SHARED_DATA")
    folder = (Path(env) if env else REPO_ROOT.parent / "shared" / "data") / "dlib_faces"
    return folder if folder.is_dir() else REPO_ROOT / "models" / "dlib_faces"


def _face_models_dir() -> Path | None:
    spec = importlib.util.find_spec("face_recognition_models")  # locates, does not import
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(list(spec.submodule_search_locations)[0]) / "models"


@pytest.fixture(scope="session")
def dlib_model_path():
    """Factory: ``dlib_model_path(name)`` -> Path of a face_recognition_models model file.

    ``name`` is e.g. ``"shape_predictor_68_face_landmarks.dat"`` or
    ``"shape_predictor_5_face_landmarks.dat"`` (the ``.dat`` may be left out).
    """

    def find(name: str) -> Path:
        folder = _face_models_dir()
        if folder is None:
            pytest.skip("package face_recognition_models is not installed")
        if not name.endswith(".dat"):
            name += ".dat"
        path = folder / name
        if not path.is_file():
            pytest.skip(f"model file not found: {path}")
        return path

    return find


@pytest.fixture(scope="session")
def native_helper():
    """The compiled helper ``hwcodesign.ert._native`` (skips when it was not built; under CI
    the session refuses to start without it)."""
    try:
        from hwcodesign.ert import _native
    except ImportError:
        pytest.skip("hwcodesign.ert._native is not built (reinstall with a C compiler)")
    return _native


@pytest.fixture(scope="session")
def postgres_cluster():
    """A running throw-away PostgreSQL cluster (see the module notes)."""
    from pg_cluster import ClusterUnavailable, start_cluster

    try:
        cluster = start_cluster()
    except ClusterUnavailable as exc:
        if _ci():
            pytest.fail(f"CI: the PostgreSQL test cluster did not start: {exc}")
        pytest.skip(f"no PostgreSQL test cluster: {exc}")
    yield cluster
    cluster.stop()


@pytest.fixture
def postgres_db(postgres_cluster, request) -> str:
    """The URL of a new, empty database on the session's cluster."""
    import re

    name = "t_" + re.sub(r"[^a-z0-9_]", "_", request.node.name.lower())[:50]
    return postgres_cluster.create_database(name)


#: tests that may skip under CI, by node id prefix, each with the reason it cannot run here.
#: Nothing in the suite needs Vitis HLS or a GPU yet, so the list is empty: under CI any skip
#: fails the run (pytest_sessionfinish), so that a missing dependency cannot pass by skipping.
CI_ALLOWED_SKIPS: dict[str, str] = {}
_SKIPS: list[tuple[str, str]] = []  # (node id, reason) of every test that skipped


def _ci() -> bool:
    return bool(os.environ.get("CI"))


def _missing_references() -> list[str]:
    """What the tests need and this machine lacks (each a short phrase)."""
    import shutil

    missing = []
    for module, what in (("dlib", "dlib (dlib-bin)"), ("torch", "torch"), ("onnx", "onnx"),
                         ("onnxruntime", "onnxruntime"), ("sklearn", "scikit-learn"),
                         ("thop", "thop (the MAC cross-check)"), ("cv2", "opencv"),
                         ("psycopg", "psycopg (the PostgreSQL driver)"),
                         ("psycopg2", "psycopg2 (postgresql+psycopg2:// URLs)")):
        if importlib.util.find_spec(module) is None:
            missing.append(what)
    if _face_models_dir() is None:
        missing.append("face_recognition_models")
    for helper in ("_native", "_train"):
        if importlib.util.find_spec(f"hwcodesign.ert.{helper}") is None:
            missing.append(f"hwcodesign's compiled helper hwcodesign.ert.{helper} (reinstall "
                           "with a C compiler)")
    compiler = os.environ.get("CXX") or "g++"
    if shutil.which(compiler) is None:
        missing.append(f"a C++ compiler ({compiler}) for the exported kernels")
    from hwcodesign.verify.csim import find_ap_types

    if find_ap_types() is None:
        missing.append("Xilinx's ap_types headers (the hls4ml wheel)")
    if shutil.which("pg_config") is None and not list(
            Path("/usr/lib/postgresql").glob("*/bin/initdb")):
        missing.append("PostgreSQL's server (pg_config, initdb, pg_ctl) for the distributed "
                       "tests")
    ruff = Path(sys.executable).with_name("ruff")
    if not ruff.is_file() and shutil.which("ruff") is None:
        missing.append("ruff")
    env = os.environ.get("HWCODESIGN_SHARED_DATA")
    data = Path(env) if env else REPO_ROOT.parent / "shared" / "data"
    for sub in ("dlib_faces", "mtcnn", "videos"):
        if not (data / sub).is_dir():
            missing.append(f"shared data {data / sub}")
    return missing


def pytest_sessionstart(session) -> None:
    """In CI nothing the comparisons need may be missing: a skip there would hide a failure."""
    if not _ci():
        return
    missing = _missing_references()
    if missing:
        raise pytest.UsageError("CI is set but the test references are missing: "
                                + "; ".join(missing))


def pytest_runtest_logreport(report) -> None:
    """Collect every skipped test with its reason."""
    if report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(
            report.longrepr)
        _SKIPS.append((report.nodeid, reason))


def _disallowed_skips() -> list[tuple[str, str]]:
    return [(node, why) for node, why in _SKIPS
            if not any(node.startswith(prefix) for prefix in CI_ALLOWED_SKIPS)]


def pytest_sessionfinish(session, exitstatus) -> None:
    """Under CI a test that skipped outside :data:`CI_ALLOWED_SKIPS` fails the run."""
    if _ci() and _disallowed_skips() and session.exitstatus == 0:
        session.exitstatus = 1


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    """Name the skips that failed a CI run, with their reasons."""
    bad = _disallowed_skips() if _ci() else []
    if bad:
        terminalreporter.section("skipped under CI (not allowed: CI_ALLOWED_SKIPS in "
                                 "tests/conftest.py)", red=True)
        for node, why in bad:
            terminalreporter.line(f"{node}: {why}")
