"""The compiled-kernel cache (ranger_est.jit): consistent with every inlined source, relocatable.

Each test builds a small package in a temporary folder: ``leaf.py`` holds a jittable function,
``kern.py`` a :func:`ranger_est.jit.kernel` that inlines it (and a factory that makes a kernel
closing over a function, as the closed loop does with an estimator's step). Modules are imported
afresh for every "process" (a new dispatcher reads the on-disk cache as a new process would).
"""

import importlib
import sys

import numba
import pytest

from ranger_est import jit

LEAF = """\
from numba.extending import register_jitable


@register_jitable
def value():
    return {value}
"""

KERN = """\
from ranger_est.jit import kernel

from . import leaf


@kernel
def total():
    return leaf.value() + 1.0


def make(step):
    @kernel
    def wrapped():
        return step() + 10.0

    return wrapped
"""


@pytest.fixture
def package(tmp_path, monkeypatch):
    """A fresh package ``jitpkg_<n>`` under tmp_path, importable; returns (root, name)."""
    name = f"jitpkg_{abs(hash(str(tmp_path))) % 10**8}"
    root = tmp_path / name
    root.mkdir()
    (root / "__init__.py").write_text("")
    (root / "leaf.py").write_text(LEAF.format(value="1.0"))
    (root / "kern.py").write_text(KERN)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "user-cache"))
    monkeypatch.setattr(numba.config, "CACHE_DIR", "")
    yield root, name
    for mod in [m for m in sys.modules if m == name or m.startswith(name + ".")]:
        del sys.modules[mod]


def _fresh_import(name):
    """Import ``name.kern`` as a new process would (new module objects, new dispatchers)."""
    for mod in [m for m in sys.modules if m == name or m.startswith(name + ".")]:
        del sys.modules[mod]
    importlib.invalidate_caches()
    return importlib.import_module(f"{name}.kern")


def _hits(dispatcher) -> int:
    return sum(dispatcher.stats.cache_hits.values())


def test_a_kernel_is_loaded_from_the_cache_by_the_next_process(package):
    root, name = package
    kern = _fresh_import(name)
    assert kern.total() == 2.0 and _hits(kern.total) == 0
    assert jit.cache_location(kern.total) == str(root / "__pycache__")
    kern = _fresh_import(name)
    assert kern.total() == 2.0 and _hits(kern.total) == 1


def test_editing_an_inlined_module_invalidates_the_kernel_that_inlines_it(package):
    root, name = package
    kern = _fresh_import(name)
    assert kern.total() == 2.0
    # numba alone keys the cache on kern.py, which does not change: it would load 2.0 again.
    (root / "leaf.py").write_text(LEAF.format(value="25.0"))  # (a new size: Python re-reads it too)
    kern = _fresh_import(name)
    assert kern.total() == 26.0
    assert _hits(kern.total) == 0
    kern = _fresh_import(name)  # the recompiled kernel is cached under the new stamp
    assert kern.total() == 26.0 and _hits(kern.total) == 1


def test_the_stamp_is_the_digest_of_the_module_and_what_it_imports(package):
    root, name = package
    kern = _fresh_import(name)
    files = jit.source_files([sys.modules[f"{name}.kern"]])
    assert str(root / "kern.py") in files and str(root / "leaf.py") in files
    before = jit.source_digest([sys.modules[f"{name}.kern"]])
    (root / "leaf.py").write_text(LEAF.format(value="700.0"))
    kern = _fresh_import(name)
    assert jit.source_digest([sys.modules[f"{name}.kern"]]) != before
    assert kern.total() == 701.0


SIZES = """\
N_STATE = {n}
"""

SIZED = """\
import numpy as np

from ranger_est.jit import kernel

from .sizes import N_STATE


@kernel
def zeros():
    return np.zeros(N_STATE)
"""


def test_a_constant_imported_by_name_is_stamped(package):
    """``from .sizes import N_STATE`` binds an int, which names no module: only the import
    statement tells the stamp where it came from; numba freezes its value into the machine code."""
    root, name = package
    (root / "sizes.py").write_text(SIZES.format(n=12))
    (root / "kern.py").write_text(SIZED)
    assert _fresh_import(name).zeros().shape == (12,)
    files = jit.source_files([sys.modules[f"{name}.kern"]])
    assert str(root / "sizes.py") in files
    (root / "sizes.py").write_text(SIZES.format(n=130))  # (a new size: Python re-reads it too)
    kern = _fresh_import(name)
    assert kern.zeros().shape == (130,) and _hits(kern.zeros) == 0
    kern = _fresh_import(name)
    assert kern.zeros().shape == (130,) and _hits(kern.zeros) == 1


def test_import_statements_resolve_relative_and_absolute_names(tmp_path):
    source = tmp_path / "m.py"
    source.write_text("import os.path\nfrom . import a\nfrom .b import c, d\nfrom ..e import f\n"
                      "def lazy():\n    from numba import njit\n")
    st = source.stat()
    names = jit._imported_names(str(source), st.st_mtime_ns, st.st_size, "pkg.sub")
    assert set(names) == {"os.path", "pkg.sub", "pkg.sub.a", "pkg.sub.b", "pkg.sub.b.c", "pkg.sub.b.d",
                          "pkg.e", "pkg.e.f", "numba", "numba.njit"}


def test_generated_kernels_are_cached_per_closed_over_function_and_follow_its_source(package):
    root, name = package
    kern = _fresh_import(name)
    leaf = sys.modules[f"{name}.leaf"]
    first = kern.make(leaf.value)
    assert first() == 11.0 and _hits(first) == 0
    kern = _fresh_import(name)
    again = kern.make(sys.modules[f"{name}.leaf"].value)
    assert again() == 11.0 and _hits(again) == 1
    # A kernel closing over another function has its own cache entry.
    other = kern.make(sys.modules[f"{name}.kern"].total)
    assert other() == 12.0 and _hits(other) == 0
    (root / "leaf.py").write_text(LEAF.format(value="30.0"))
    kern = _fresh_import(name)
    changed = kern.make(sys.modules[f"{name}.leaf"].value)
    assert changed() == 40.0 and _hits(changed) == 0


def test_an_unwritable_package_folder_falls_back_to_the_user_cache_directory(package, monkeypatch):
    root, name = package
    in_tree = str(root / "__pycache__")
    writable = jit._writable.__wrapped__
    monkeypatch.setattr(jit, "_writable", lambda folder: folder != in_tree and writable(folder))
    kern = _fresh_import(name)
    assert kern.total() == 2.0
    location = jit.cache_location(kern.total)
    assert location.startswith(str(jit.user_cache_dir())) and "ranger_est" in location
    assert str(jit.user_cache_dir()).startswith(str(root.parent / "user-cache"))
    kern = _fresh_import(name)
    assert kern.total() == 2.0 and _hits(kern.total) == 1
    assert not (root / "__pycache__").exists() or not any((root / "__pycache__").glob("*.nbi"))


def test_numba_cache_dir_takes_precedence(package, tmp_path, monkeypatch):
    root, name = package
    monkeypatch.setattr(numba.config, "CACHE_DIR", str(tmp_path / "numba-dir"))
    kern = _fresh_import(name)
    assert kern.total() == 2.0
    assert jit.cache_location(kern.total).startswith(str(tmp_path / "numba-dir"))


def test_nothing_writable_compiles_in_memory(package, monkeypatch):
    root, name = package
    monkeypatch.setattr(jit, "_writable", lambda folder: False)
    kern = _fresh_import(name)
    assert kern.total() == 2.0
    assert jit.cache_location(kern.total) is None


def test_kernel_refuses_an_explicit_cache_option():
    with pytest.raises(TypeError, match="always caches"):
        jit.kernel(cache=True)


def test_every_kernel_of_the_package_uses_the_consistent_cache():
    """No module compiles with numba's own cache (whose stamp is the function's file alone)."""
    import pathlib

    import ranger_est

    source = pathlib.Path(ranger_est.__file__).parent
    offenders = [str(p.relative_to(source)) for p in source.rglob("*.py")
                 if "cache=True" in p.read_text() and p.name != "jit.py"]
    assert offenders == []


def test_source_files_of_a_package_kernel_include_the_modules_it_inlines():
    from ranger_est.sensors import kernel as sensor_kernel

    files = {f.replace("\\", "/").split("ranger_est/")[-1] for f in jit.source_files([sensor_kernel])}
    for name in ("sensors/kernel.py", "sensors/adc.py", "sensors/gyro.py", "sensors/accelerometer.py",
                 "sensors/contact.py", "sensors/encoder.py", "sensors/filters.py", "sensors/packed.py", "jit.py"):
        assert name in files
