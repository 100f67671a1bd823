"""Load the compiled kernel of another git revision beside the current one, for side-by-side
benchmarks (``--baseline REV``): app/model/kernel.py and dynamics.py of REV are written to a
temporary folder as modules of their own (kept, so numba's cache there is reused)."""

from __future__ import annotations

import importlib
import subprocess
import sys
import tempfile
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parents[1]


def load_kernel(rev: str) -> tuple[ModuleType, str]:
    """(kernel module of ``rev``, short commit id)."""
    sha = subprocess.run(["git", "rev-parse", "--short=12", rev], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout.strip()
    folder = Path(tempfile.gettempdir()) / f"afogait-baseline-{sha}"
    folder.mkdir(exist_ok=True)
    dyn, ker = f"baseline_dynamics_{sha}", f"baseline_kernel_{sha}"
    for name, path in ((dyn, "app/model/dynamics.py"), (ker, "app/model/kernel.py")):
        target = folder / f"{name}.py"
        if not target.exists():  # unchanged files keep numba's cache valid
            text = subprocess.run(["git", "show", f"{sha}:{path}"], cwd=ROOT, check=True,
                                  capture_output=True, text=True).stdout
            text = text.replace("from app.model.dynamics import", f"from {dyn} import")
            target.write_text(text)
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))
    return importlib.import_module(ker), sha
