"""The first run of a fresh clone: ``companion demo`` in a new copy of the tree with an empty numba
cache must complete the first time (the kernels compile before the link opens, on both sides,
and nothing compiles in flight)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest

from tests.harness import ROOT

pytestmark = pytest.mark.slow

LIMIT_S = 900.0  # two cold compiles side by side on a small machine, then a 15 s flight


def _tree_files() -> list[str]:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("needs the git checkout (git ls-files) to copy the tree")
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"], cwd=ROOT,
                         capture_output=True, check=True).stdout
    return [f for f in out.decode().split("\0") if f]


def test_demo_in_a_fresh_copy_with_an_empty_cache_completes(tmp_path):
    copy = tmp_path / "flowpilot"
    for name in _tree_files():
        src = ROOT / name
        if src.is_file():
            (copy / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, copy / name)
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(copy), PYTHONUNBUFFERED="1")
    out_dir = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "companion.app.cli", "demo", "--out", str(out_dir)], cwd=copy, env=env,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=LIMIT_S)
    output = proc.stdout
    report = json.loads((out_dir / "report.json").read_text()) if (out_dir / "report.json").exists() else {}
    assert report.get("status") == "completed", output[-4000:]
    assert proc.returncode == 0
    assert report["failsafes"] == [] and "FAILSAFE" not in output, output[-4000:]
    assert report["collided"] is False
    # it compiled, said so, and did it in the copy (the kernels are filed under the copy's folders)
    assert "compiling the guidance kernels" in output
    from numba.core.caching import _CacheLocator

    (versions,) = list(cache.iterdir())  # the one folder of these sources' digest, inside the folder given
    filed = {p.name for p in versions.iterdir()}
    for package in ("companion/core", "sim/physics", "sim/autopilot"):  # the folders with numba kernels
        assert _CacheLocator.get_suitable_cache_subpath(str(copy / package / "__init__.py")) in filed, filed


def _cache_dir_in_a_child(env: dict) -> str:
    code = "import flowpilot.compiled, os; print(os.environ['NUMBA_CACHE_DIR'])"
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                          check=True).stdout.strip()


def test_a_cache_folder_the_user_names_holds_one_folder_per_version_of_the_sources(tmp_path):
    """numba keys its cache by each function's own file: a kernel inlining another module's code
    (the control tick inlines the field) would load stale after an update.  So the folder a user
    names in NUMBA_CACHE_DIR holds a folder named by the sources' digest, and a process started by
    a configured one (the simulator, the companion) keeps that folder rather than nesting another."""
    from flowpilot.compiled import _sources_digest

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "mine"))
    chosen = _cache_dir_in_a_child(env)
    assert chosen == str(tmp_path / "mine" / _sources_digest())
    assert _cache_dir_in_a_child(dict(env, NUMBA_CACHE_DIR=chosen)) == chosen


def test_the_warm_up_leaves_its_objects_to_no_full_collection_in_flight():
    """What the kernels' compile leaves (numba keeps its types, IR and dispatchers) is collected and
    frozen once the warm-up is done, so that a full collection in flight does not walk it: over a
    cold compile's objects one took 0.5-0.8 s beside the simulator, past the telemetry timeout.
    Run in a child: freezing is for the whole process."""
    code = (
        "import gc, logging, flowpilot.compiled as c\n"
        "kept = []\n"
        "def work():\n"
        "    kept.extend([i] for i in range(200000))  # long-lived, as the compiler's are\n"
        "    [[i] for i in range(100000)]  # garbage\n"
        "gc.disable()\n"
        "before = gc.get_freeze_count()\n"
        "c.run_with_notice(work, 'compiling', logging.getLogger('t'))\n"
        "print(before, gc.get_freeze_count(), gc.get_count()[2])\n"
    )
    before, frozen, young_old = map(int, subprocess.run([sys.executable, "-c", code], cwd=ROOT,
                                                         capture_output=True, text=True, check=True).stdout.split())
    assert before == 0
    assert frozen >= 200000  # the work's survivors are frozen
    assert young_old == 0  # and nothing is left waiting in the generations a full collection walks
