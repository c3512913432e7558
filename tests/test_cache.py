"""The kernel cache is dropped as a whole when any module's source changes."""

from qmadrc import _cache


def test_cache_is_dropped_when_a_source_changes(tmp_path, monkeypatch):
    pkg = tmp_path / "qmadrc"
    (pkg / "__pycache__").mkdir(parents=True)
    (pkg / "plant.py").write_text("x = 1\n")
    (pkg / "batch.py").write_text("y = 2\n")
    monkeypatch.setattr(_cache, "_PKG", pkg)
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    _cache.refresh()
    kernel = pkg / "__pycache__" / "batch._batch_kernel-35.py311.nbi"
    kernel.write_text("cached")
    _cache.refresh()  # nothing changed: kept
    assert kernel.exists()
    (pkg / "plant.py").write_text("x = 3\n")  # a dependency changed, not batch.py itself
    _cache.refresh()
    assert not kernel.exists()


def test_importing_the_package_touches_no_file_and_the_first_use_checks_once(tmp_path):
    import subprocess
    import sys

    code = (
        "import qmadrc, qmadrc.scenario, qmadrc.engine, qmadrc.batch, qmadrc._cache as c\n"
        "assert not c._checked\n"
        "c.refresh = lambda: print('checked')\n"
        "from qmadrc.plant import pack\n"
        "pack(); pack()\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["checked"]
