"""numba's cache is keyed on every source of the package (``qdsega.numba_cache``)."""

import os
import subprocess
import sys

from qdsega import numba_cache


def test_any_edit_to_any_source_gives_another_cache(tmp_path):
    (tmp_path / "tasks").mkdir()
    (tmp_path / "core.py").write_text("def f(x):\n    return x + 1\n")
    (tmp_path / "tasks" / "step.py").write_text("def g(x):\n    return 10 * x\n")
    first = numba_cache.sources_digest(tmp_path)
    assert numba_cache.sources_digest(tmp_path) == first  # unchanged: the same cache
    (tmp_path / "tasks" / "step.py").write_text("def g(x):\n    return 20 * x\n")
    edited = numba_cache.sources_digest(tmp_path)
    assert edited != first  # a callee in another file: numba alone would not see it
    (tmp_path / "tasks" / "notes.txt").write_text("not a source")
    assert numba_cache.sources_digest(tmp_path) == edited
    (tmp_path / "tasks" / "step.py").rename(tmp_path / "tasks" / "steps.py")
    assert numba_cache.sources_digest(tmp_path) != edited  # a renamed file too


def test_importing_the_package_points_numba_at_that_cache(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    code = "import qdsega, numba; print(numba.config.CACHE_DIR)"
    out = subprocess.run([sys.executable, "-c", code], env=env, check=True,
                         capture_output=True, text=True).stdout.strip()
    assert out == str(tmp_path / "qdsega" / "numba" / numba_cache.sources_digest())
    # numba imported first: its config is set all the same
    code = "import numba, qdsega; print(numba.config.CACHE_DIR)"
    assert subprocess.run([sys.executable, "-c", code], env=env, check=True,
                          capture_output=True, text=True).stdout.strip() == out
    # a directory the user chose is kept
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")
    code = "import qdsega, numba; print(numba.config.CACHE_DIR)"
    assert subprocess.run([sys.executable, "-c", code], env=env, check=True,
                          capture_output=True, text=True).stdout.strip() == str(tmp_path / "mine")
