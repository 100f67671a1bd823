"""numba's on-disk cache is kept per version of the compiled sources (app.numba_cache).

numba revalidates a cached function by its own file only; a kernel that compiles a function of
another file into itself would run the old one after that file alone changed. These tests show
the hazard with numba itself and that the versioned cache removes it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from app import numba_cache
from app.numba_cache import (
    KEEP,
    PREFIX,
    cache_base,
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
    assert cache_base({}, default) == default
    assert cache_base({"NUMBA_CACHE_DIR": ""}, default) == default
    assert cache_base({"NUMBA_CACHE_DIR": str(tmp_path / "c")}, default) == tmp_path / "c"
    inherited = tmp_path / "c" / f"{PREFIX}0123456789abcdef"
    assert cache_base({"NUMBA_CACHE_DIR": str(inherited)}, default) == tmp_path / "c"


def test_only_the_most_recently_used_versions_are_kept(tmp_path: Path) -> None:
    made = []
    for i in range(KEEP + 2):
        path = tmp_path / f"{PREFIX}{i:016x}"
        path.mkdir()
        (path / "entry.nbi").write_text("cache")
        os.utime(path, (1_000_000 + i, 1_000_000 + i))
        made.append(path)
    (tmp_path / "not-ours").mkdir()
    current = made[0]  # the oldest, but in use: never removed
    removed = prune(tmp_path, current=current)
    assert sorted(removed) == sorted(made[1:2])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        [current.name, "not-ours", *(p.name for p in made[2:])]
    )


def test_an_unwritable_base_leaves_numbas_own_locations(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(blocker / "cache"))
    root = _tree(tmp_path)
    assert use_versioned_numba_cache(root) is None
    assert os.environ["NUMBA_CACHE_DIR"] == str(blocker / "cache")


def test_afogaits_kernels_compile_into_the_directory_of_their_sources_version() -> None:
    import numba.core.config

    import app.model.kernel  # noqa: F401  (imported for its cached functions)

    where = Path(numba.core.config.CACHE_DIR)
    assert where.name == PREFIX + numba_sources_key()
    assert os.environ["NUMBA_CACHE_DIR"] == str(where)


_CALLER = """
from numba import njit

from kern.callee import g


@njit(cache=True)
def f():
    return g()
"""

_CALLEE = """
from numba import njit


@njit(cache=True)
def g():
    return {value}
"""


def _package(tmp_path: Path, versioned: bool) -> Path:
    root = tmp_path / ("versioned" if versioned else "plain")
    kern = root / "kern"
    kern.mkdir(parents=True)
    init = ""
    if versioned:
        init = textwrap.dedent(
            f"""
            from pathlib import Path
            import sys
            sys.path.insert(0, {str(ROOT)!r})
            from app.numba_cache import use_versioned_numba_cache
            use_versioned_numba_cache(Path(__file__).parent.parent, ("kern",))
            """
        )
    (kern / "__init__.py").write_text(init)
    (kern / "caller.py").write_text(_CALLER)
    (kern / "callee.py").write_text(_CALLEE.format(value=1))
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
    (root / "kern" / "callee.py").write_text(_CALLEE.format(value=2))
    # numba alone keeps the caller's cached code (its own file is unchanged): the old callee
    assert _run(root, cache) == (2 if versioned else 1)


def test_the_module_imports_nothing_of_numba_by_itself() -> None:
    code = "import sys; import app.numba_cache; print('numba' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "False"
    assert numba_cache.NUMBA_PACKAGES == ("model", "imu")
