"""numba's on-disk cache is kept per version of the compiled sources (app.numba_cache).

numba revalidates a cached function by its own file only; a kernel that compiles a function of
another file into itself would run the old one after that file alone changed. These tests show
the hazard with numba itself and that the versioned cache removes it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from app import numba_cache
from app.numba_cache import (
    KEEP,
    KEEP_UNUSED_S,
    PREFIX,
    cache_bases,
    numba_sources_key,
    prune,
    use_versioned_numba_cache,
)

ROOT = Path(__file__).resolve().parents[2]


def _tree(tmp_path: Path) -> Path:
    root = tmp_path / "src"
    for package, source in (("model", "x = 1\n"), ("imu", "y = 2\n")):
        (root / package).mkdir(parents=True)
        (root / package / "__init__.py").write_text("")
        (root / package / "code.py").write_text(source)
    return root


def test_the_key_changes_with_any_compiled_source_and_with_nothing_else(tmp_path: Path) -> None:
    root = _tree(tmp_path)
    key = numba_sources_key(root)
    assert numba_sources_key(root) == key
    (root / "notes.txt").write_text("not a source of the compiled packages")
    (root / "other").mkdir()
    (root / "other" / "m.py").write_text("z = 3\n")
    assert numba_sources_key(root) == key
    (root / "imu" / "code.py").write_text("y = 3\n")
    edited = numba_sources_key(root)
    assert edited != key
    (root / "model" / "new.py").write_text("")
    assert numba_sources_key(root) not in (key, edited)


def test_a_child_that_inherits_a_versioned_directory_keys_its_own_beside_it(tmp_path: Path) -> None:
    default = tmp_path / "default"
    user_tmp = cache_bases({}, default)[-1]
    assert user_tmp.parent == Path(tempfile.gettempdir())
    assert cache_bases({}, default) == [default, user_tmp]
    assert cache_bases({"NUMBA_CACHE_DIR": ""}, default) == [default, user_tmp]
    given = tmp_path / "c"
    assert cache_bases({"NUMBA_CACHE_DIR": str(given)}, default) == [given, default, user_tmp]
    inherited = given / f"{PREFIX}0123456789abcdef"
    assert cache_bases({"NUMBA_CACHE_DIR": str(inherited)}, default)[0] == given
    # a directory of the user's that merely starts like one is the user's own base
    own = given / f"{PREFIX}mine"
    assert cache_bases({"NUMBA_CACHE_DIR": str(own)}, default)[0] == own


def test_old_versions_go_only_when_unused_an_hour_beyond_the_three_latest(tmp_path: Path) -> None:
    now = 10_000_000.0
    made = []
    for i in range(KEEP + 3):
        path = tmp_path / f"{PREFIX}{i:016x}"
        path.mkdir()
        (path / "entry.nbi").write_text("cache")
        made.append(path)
    ages_s = [7200, 7100, 7000, 1800, 60, 30]  # made[0] the oldest
    for path, age in zip(made, ages_s, strict=True):
        os.utime(path, (now - age, now - age))
    (tmp_path / "not-ours").mkdir()
    (tmp_path / f"{PREFIX}mine").mkdir()  # not a key: never touched
    current = made[0]  # the oldest, but this process's: never removed
    removed = prune(tmp_path, current=current, now=now)
    # the three latest (30, 60, 1800 s) stay; of the others, only those unused for an hour go
    assert sorted(removed) == sorted(made[1:3])
    left = {p.name for p in tmp_path.iterdir()}
    assert left == {current.name, "not-ours", f"{PREFIX}mine", *(p.name for p in made[3:])}
    assert KEEP_UNUSED_S == 3600.0


def test_an_unwritable_cache_dir_falls_back_to_the_next_base_never_to_numbas_own(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(blocker / "cache"))
    monkeypatch.setattr(numba_cache, "_process_key", None)
    monkeypatch.setattr(numba_cache, "_process_dir", None)
    root = _tree(tmp_path)
    where = use_versioned_numba_cache(root, default_base=tmp_path / "default")
    assert where == tmp_path / "default" / (PREFIX + numba_sources_key(root))
    assert os.environ["NUMBA_CACHE_DIR"] == str(where)
    # nothing writable at all: a private directory, not numba's in-tree __pycache__
    monkeypatch.setattr(numba_cache, "_process_key", None)
    monkeypatch.setattr(numba_cache, "_process_dir", None)
    monkeypatch.setattr(numba_cache, "cache_bases", lambda environ, default: [blocker / "x"])
    private = use_versioned_numba_cache(root, default_base=blocker / "y")
    assert private.name.startswith("afogait-numba-private-") and private.is_dir()


def test_sources_edited_after_the_key_was_taken_cache_privately(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(numba_cache, "_process_key", None)
    monkeypatch.setattr(numba_cache, "_process_dir", None)
    root = _tree(tmp_path)
    first = use_versioned_numba_cache(root, default_base=tmp_path / "base")
    assert first.name == PREFIX + numba_sources_key(root)
    assert use_versioned_numba_cache(root, default_base=tmp_path / "base") == first
    (root / "model" / "code.py").write_text("x = 2\n")  # edited while this process runs
    later = use_versioned_numba_cache(root, default_base=tmp_path / "base")
    assert later.name.startswith("afogait-numba-private-")
    assert os.environ["NUMBA_CACHE_DIR"] == str(later)
    (root / "model" / "code.py").write_text("x = 1\n")  # reverted: still private here
    assert use_versioned_numba_cache(root, default_base=tmp_path / "base") == later


def test_afogaits_kernels_compile_into_the_directory_of_their_sources_version() -> None:
    from app.imu import csv_numeric, orientation
    from app.model import dynamics, kernel, phase

    versioned = PREFIX + numba_sources_key()
    for module in (dynamics, kernel, phase, csv_numeric, orientation):
        compiled = [f for f in vars(module).values()  # its @njit(cache=True) functions
                    if hasattr(getattr(f, "_cache", None), "_cache_path")
                    and f.__module__ == module.__name__]  # fmt: skip
        assert compiled, module.__name__
        for function in compiled:
            # where numba put this function's cache when it was decorated
            where = Path(function._cache._cache_path)
            assert where.parent.name == versioned, (module.__name__, function.__name__, where)


_VERSIONED_HEADER = """
import sys
from pathlib import Path

sys.path.insert(0, {root!r})
from app.numba_cache import use_versioned_numba_cache

use_versioned_numba_cache(Path(__file__).parent.parent, ("kern",))
"""

_CALLER = """
from numba import njit

from kern.callee import g
{header}

@njit(cache=True)
def f():
    return g()
"""

_CALLEE = """
from numba import njit
{header}

@njit(cache=True)
def g():
    return {value}
"""


def _package(tmp_path: Path, versioned: bool) -> Path:
    root = tmp_path / ("versioned" if versioned else "plain")
    kern = root / "kern"
    kern.mkdir(parents=True)
    header = _VERSIONED_HEADER.format(root=str(ROOT)) if versioned else ""
    (kern / "__init__.py").write_text("")
    (kern / "caller.py").write_text(_CALLER.format(header=header))
    (kern / "callee.py").write_text(_CALLEE.format(header=header, value=1))
    return root


def _run(root: Path, cache: Path) -> int:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(root)}
    out = subprocess.run(
        [sys.executable, "-c", "from kern.caller import f; print(f())"],
        env=env, cwd=root, capture_output=True, text=True, timeout=300, check=True,
    )  # fmt: skip
    return int(out.stdout.strip())


@pytest.mark.parametrize("versioned", [False, True], ids=["numba alone", "versioned cache"])
def test_a_callee_edited_in_another_file_is_recompiled_only_with_the_versioned_cache(
    tmp_path: Path, versioned: bool
) -> None:
    root = _package(tmp_path, versioned)
    cache = tmp_path / "numba-cache"
    assert _run(root, cache) == 1
    time.sleep(0.01)
    header = _VERSIONED_HEADER.format(root=str(ROOT)) if versioned else ""
    (root / "kern" / "callee.py").write_text(_CALLEE.format(header=header, value=2))
    # numba alone keeps the caller's cached code (its own file is unchanged): the old callee
    assert _run(root, cache) == (2 if versioned else 1)


def test_the_module_imports_nothing_of_numba_by_itself() -> None:
    code = "import sys; import app.numba_cache; print('numba' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "False"
    assert numba_cache.NUMBA_PACKAGES == ("model", "imu")
