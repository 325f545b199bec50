"""The native kernel's cache (qirl_torch.native, docs/native-cache.md): private, never loads a
foreign or writable library, rebuilds a broken one, and checks the C struct layout field by field.

Every test points ``QIRL_NATIVE_CACHE`` at its own folder and forgets the process's loaded library
(``native._lib``; monkeypatch puts it back afterwards)."""

import ctypes
import os
import re
import shutil
import stat
import subprocess
import sys
import time
import warnings

import pytest
import torch

from qirl_envs import MARKOV58_STARTS, load_markov58
from qirl_torch import Hyperparameters, native
from qirl_torch.configs import make_qirl
from qirl_torch.learner import TabularLearner

CC = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
pytestmark = pytest.mark.skipif(CC is None or not native.available(), reason="needs a C compiler (cc)")


def run_chain(backend="auto"):
    """(backend chosen, result) of 8 QiRL learners on the 58-state chain, 5 episodes."""
    hp = Hyperparameters.grid(eta=[0.05, 0.1], start_state=list(MARKOV58_STARTS), seed=[3])
    learner = TabularLearner(load_markov58(), make_qirl("paper"), hp, 5, 200, backend=backend)
    return learner.backend, learner.run()


@pytest.fixture(scope="module")
def reference():
    """The run with the process's own (default cache) library."""
    backend, result = run_chain("native")
    assert backend == "native"
    return result


@pytest.fixture
def cache(monkeypatch, tmp_path):
    """No library loaded, the cache in tmp_path/cache (not created yet)."""
    monkeypatch.setattr(native, "_lib", None)
    monkeypatch.setattr(native, "_lib_error", None)
    folder = tmp_path / "cache"
    monkeypatch.setenv("QIRL_NATIVE_CACHE", str(folder))
    return folder


def library_path():
    folder, name = native.cache_file()
    return os.path.join(folder, name)


def compile_library(path, source):
    src = str(path) + ".c"
    with open(src, "w") as fh:
        fh.write(source)
    subprocess.run([CC, "-shared", "-fPIC", src, "-o", str(path)], check=True, capture_output=True)
    os.unlink(src)


def plant(path, marker):
    """A library at ``path`` whose constructor writes ``marker`` when it is loaded; checked live
    (loaded in another process, which must write the marker)."""
    compile_library(path, '#include <stdio.h>\n__attribute__((constructor)) static void planted(void) {\n'
                          f'    FILE *f = fopen("{marker}", "w");\n    if (f) fputs("ran", f), fclose(f);\n}}\n')
    subprocess.run([sys.executable, "-c", f"import ctypes; ctypes.CDLL({str(path)!r})"], check=True)
    assert os.path.exists(marker), "the planted library must run its constructor when loaded"
    os.unlink(marker)


def assert_refused(marker, match):
    """backend='auto' falls back to 'fused' with a RuntimeWarning naming the reason; nothing ran."""
    with pytest.warns(RuntimeWarning, match=match):
        backend, _ = run_chain()
    assert backend == "fused"
    assert not native.available()
    assert re.search(match, native.unavailable_reason())
    assert not os.path.exists(marker), "the planted library was loaded"


def test_planted_library_in_a_world_writable_folder_is_not_loaded(cache, tmp_path):
    cache.mkdir()
    os.chmod(cache, 0o777)
    marker = tmp_path / "marker"
    plant(library_path(), marker)
    assert_refused(marker, "cache folder .* is writable by its group or by everyone")
    assert "mode 0777" in native.unavailable_reason()
    assert os.path.exists(library_path())  # refused, not touched


@pytest.mark.parametrize("mode", [0o770, 0o702])
def test_group_or_world_writable_library_file_is_not_loaded(cache, tmp_path, mode):
    """Our own file in a private folder, but writable by others: refused."""
    cache.mkdir(mode=0o700)
    marker = tmp_path / "marker"
    plant(library_path(), marker)
    os.chmod(library_path(), mode)
    assert_refused(marker, "cached kernel .* is writable by its group or by everyone")
    assert f"mode {mode:04o}" in native.unavailable_reason()


def test_symlink_at_the_library_path_is_not_loaded(cache, tmp_path):
    cache.mkdir(mode=0o700)
    marker = tmp_path / "marker"
    target = tmp_path / "elsewhere.so"
    plant(target, marker)
    os.chmod(target, 0o700)
    os.symlink(target, library_path())
    assert_refused(marker, "is a symbolic link")


@pytest.mark.skipif(os.geteuid() != 0, reason="giving a file to another user needs root")
@pytest.mark.parametrize("what", ["folder", "file"])
def test_folder_or_file_of_another_user_is_not_loaded(cache, tmp_path, what):
    cache.mkdir(mode=0o700)
    marker = tmp_path / "marker"
    plant(library_path(), marker)
    os.chmod(library_path(), 0o700)
    os.chown(cache if what == "folder" else library_path(), 65534, 65534)
    assert_refused(marker, "is owned by uid 65534, not by this user")


@pytest.mark.parametrize("content", ["empty", "garbage", "another-library"])
def test_broken_cached_library_is_rebuilt(cache, tmp_path, content, reference):
    """An empty, garbage or foreign library at the exact cache path (private, ours): removed,
    rebuilt, and the native backend works, with no warning."""
    cache.mkdir(mode=0o700)
    path = library_path()
    if content == "another-library":
        compile_library(path, "int not_the_kernel(void) { return 1; }\n")
    else:
        with open(path, "wb") as fh:
            fh.write(b"" if content == "empty" else b"\x7fELF not really a shared object" * 10)
    os.chmod(path, 0o700)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        assert native.available(), native.unavailable_reason()
        backend, result = run_chain()
    assert backend == "native"
    assert torch.equal(result.steps, reference.steps) and torch.equal(result.returns, reference.returns)
    st = os.stat(path)
    assert st.st_size > 20000 and stat.S_IMODE(st.st_mode) == 0o700


def test_failed_rebuild_makes_the_backend_unavailable_with_the_reason(cache, tmp_path, monkeypatch):
    """The cached file is empty and the 'compiler' writes garbage: no OSError, a warning, 'fused';
    no build file left behind."""
    cache.mkdir(mode=0o700)
    with open(library_path(), "wb"):
        pass
    os.chmod(library_path(), 0o700)
    fake = tmp_path / "fake-cc"
    fake.write_text('#!/bin/sh\nwhile [ "$1" != "-o" ]; do shift; done\necho junk > "$2"\n')
    fake.chmod(0o700)
    monkeypatch.setattr(native, "_compiler", lambda: str(fake))
    assert_refused(tmp_path / "marker", "is unusable")
    reason = native.unavailable_reason()
    assert "the cached file: it does not load" in reason and "then the freshly built file: it does not load" in reason
    assert [n for n in os.listdir(cache) if n.startswith(native.BUILD_PREFIX)] == []
    with pytest.raises(RuntimeError, match="is unusable"):
        native.library()


def test_failed_build_leaves_no_build_file(cache, tmp_path, monkeypatch):
    fake = tmp_path / "failing-cc"
    fake.write_text("#!/bin/sh\necho 'no such flag' >&2\nexit 1\n")
    fake.chmod(0o700)
    monkeypatch.setattr(native, "_compiler", lambda: str(fake))
    assert_refused(tmp_path / "marker", "building the native backend failed")
    assert "no such flag" in native.unavailable_reason()
    assert os.listdir(cache) == []


def test_stale_build_files_are_removed(cache):
    """A build file of ours older than STALE_BUILD_SECONDS (a killed build) goes; a fresh one (a
    concurrent build) and other files stay."""
    cache.mkdir(mode=0o700)
    stale, fresh = (cache / f"{native.BUILD_PREFIX}{n}.so" for n in ("stale", "fresh"))
    other = cache / "notes.txt"
    for p in (stale, fresh, other):
        p.write_bytes(b"partial")
    old = time.time() - native.STALE_BUILD_SECONDS - 60
    os.utime(stale, (old, old))
    os.utime(other, (old, old))
    assert native.available()
    assert not stale.exists() and fresh.exists() and other.exists()


def test_cache_folder_and_missing_parents_are_created_private(cache, monkeypatch):
    deep = cache / "a" / "b"
    monkeypatch.setenv("QIRL_NATIVE_CACHE", str(deep))
    old_umask = os.umask(0o002)  # a permissive umask must not make them group-writable
    try:
        assert native.available(), native.unavailable_reason()
    finally:
        os.umask(old_umask)
    for folder in (cache, cache / "a", deep):
        assert stat.S_IMODE(os.stat(folder).st_mode) == 0o700, folder
    st = os.stat(library_path())
    assert os.path.dirname(library_path()) == str(deep)
    assert stat.S_IMODE(st.st_mode) == 0o700 and st.st_uid == os.geteuid()
    assert os.listdir(deep) == [os.path.basename(library_path())]  # no build file left


def test_existing_private_folder_of_mode_0755_is_accepted(cache):
    cache.mkdir(mode=0o755)
    os.chmod(cache, 0o755)
    assert native.available(), native.unavailable_reason()


def _variant(fields):
    return type("_Job", (ctypes.Structure,), {"_fields_": fields})


JOB = native._Job._fields_
LAYOUTS = {
    "swapped-S-A": (_variant([JOB[1], JOB[0]] + JOB[2:]),
                        r"field 0 is 'S' at offset 0 \(8 bytes\) in C but 'A' at offset 0 \(8 bytes\) in _Job"),
    "E-int32": (_variant(JOB[:3] + [("E", ctypes.c_int32)] + JOB[4:]),
                   r"field 3 is 'E' at offset 24 \(8 bytes\) in C but 'E' at offset 24 \(4 bytes\)"),
    "last-missing": (_variant(JOB[:-1]), r"'status_value' at offset \d+ \(8 bytes\) in C but nothing in _Job"),
}


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_job_layout_is_checked_field_by_field(cache, monkeypatch, layout):
    """A ctypes _Job that differs from C's Job in one field (same total size for the first two)
    makes the library unusable with a message naming the field."""
    job, message = LAYOUTS[layout]
    monkeypatch.setattr(native, "_Job", job)
    with pytest.warns(RuntimeWarning, match=message):
        assert not native.available()
    assert "native_kernel.c's Job does not match qirl_torch.backends.native._Job" in native.unavailable_reason()


def test_layout_exports_match_the_struct():
    """The exported field list is complete: names, offsets and sizes cover sizeof(Job) with no gap."""
    lib = native.library()
    names = lib.qirl_native_job_field_names().decode().split(",")
    n = len(names)
    offsets, sizes = (ctypes.c_int64 * n)(), (ctypes.c_int64 * n)()
    assert lib.qirl_native_job_offsets(offsets, n) == n == lib.qirl_native_job_field_sizes(sizes, n)
    assert names == [f for f, _ in native._Job._fields_]
    assert offsets[0] == 0 and offsets[n - 1] + sizes[n - 1] == lib.qirl_native_job_size()
    assert all(offsets[i] + sizes[i] == offsets[i + 1] for i in range(n - 1))  # all 8-byte fields: no padding
