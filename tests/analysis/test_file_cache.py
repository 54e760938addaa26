"""The bounded, reference-counted cache of open HDF5 handles."""

from __future__ import annotations

import random
import threading

import h5py
import numpy as np
import pytest

from sphooc.analysis.io._file_cache import FileCache
from sphooc.analysis.io._sources import HDF5_FILES, RAW_FILES, HDF5DatasetSource
from sphooc.errors import InputError


class FakeHandle:
    """A handle that fails loudly when used after it was closed."""

    def __init__(self, path: str, version: int) -> None:
        self.path = path
        self.version = version
        self.closed = False

    def read(self) -> tuple[str, int]:
        assert not self.closed, f"{self.path} read after close"
        return self.path, self.version

    def close(self) -> None:
        assert not self.closed, f"{self.path} closed twice"
        self.closed = True


class FakeFiles:
    """Files by name with a version that changes when a file is rewritten."""

    def __init__(self) -> None:
        self.versions: dict[str, int] = {}
        self.opened: list[FakeHandle] = []
        self.lock = threading.Lock()

    def open(self, path: str) -> FakeHandle:
        with self.lock:
            handle = FakeHandle(path, self.versions.get(path, 0))
            self.opened.append(handle)
            return handle

    def signature(self, path: str) -> tuple[int, int, int]:
        return (0, 0, self.versions.get(path, 0))

    def cache(self, maxsize: int) -> FileCache:
        return FileCache(self.open, maxsize, signature=self.signature)

    def open_now(self) -> list[FakeHandle]:
        return [h for h in self.opened if not h.closed]


def test_the_bound_is_respected_and_the_least_recently_used_goes_first() -> None:
    files = FakeFiles()
    cache = files.cache(2)
    for name in ("/a", "/b", "/a", "/c"):  # /a is read again before /c comes
        with cache.acquire(name) as handle:
            handle.read()
    assert len(cache) == 2 and "/a" in cache and "/c" in cache and "/b" not in cache
    assert [h.path for h in files.open_now()] == ["/a", "/c"]
    assert len(files.opened) == 3  # /a was reused, not reopened


def test_a_borrowed_handle_is_never_closed() -> None:
    files = FakeFiles()
    cache = files.cache(1)
    with cache.acquire("/a") as a, cache.acquire("/b") as b, cache.acquire("/c") as c:
        # Three borrowed at once with room for one: all stay open.
        assert len(cache) == 3 and cache.borrowed("/a") == 1
        for handle in (a, b, c):
            handle.read()
        cache.close("/b")  # closing a borrowed file waits for its borrower
        b.read()
    assert b.closed and len(cache) == 1 and len(files.open_now()) == 1


def test_an_evicted_file_is_reopened_transparently() -> None:
    files = FakeFiles()
    cache = files.cache(1)
    with cache.acquire("/a") as first:
        first.read()
    with cache.acquire("/b"):
        pass
    assert first.closed
    with cache.acquire("/a") as again:
        assert again is not first and again.read() == ("/a", 0)


def test_a_changed_file_is_reopened_while_old_readers_finish() -> None:
    files = FakeFiles()
    cache = files.cache(4)
    with cache.acquire("/a") as old:
        files.versions["/a"] = 1
        with cache.acquire("/a") as new:
            assert new.read() == ("/a", 1)
            assert old.read() == ("/a", 0)  # still open for its borrower
    assert old.closed and not new.closed and len(cache) == 1


def test_threads_share_a_small_cache_safely() -> None:
    files = FakeFiles()
    cache = files.cache(3)
    names = [f"/f{i}" for i in range(8)]
    errors: list[BaseException] = []

    def reader(seed: int) -> None:
        rng = random.Random(seed)
        try:
            for _ in range(400):
                with cache.acquire(rng.choice(names)) as handle:
                    handle.read()
                    if rng.random() < 0.1:
                        with cache.acquire(rng.choice(names)) as other:
                            other.read()
                            handle.read()
        except BaseException as error:  # re-raised in the main thread
            errors.append(error)

    threads = [threading.Thread(target=reader, args=(seed,)) for seed in range(6)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert not errors, errors[0]
    assert len(cache) <= 3 and len(files.open_now()) == len(cache)
    cache.clear()
    assert not files.open_now()


def test_maxsize_must_be_positive() -> None:
    with pytest.raises(InputError, match="maxsize"):
        FakeFiles().cache(0)


def test_hdf5_sources_read_through_a_cache_of_one_handle(tmp_path, monkeypatch) -> None:
    paths = []
    for i in range(3):
        path = tmp_path / f"part{i}.hdf5"
        with h5py.File(path, "w") as f:
            f["x"] = np.arange(10.0) + 100 * i
        paths.append(path)
    monkeypatch.setattr(HDF5_FILES, "maxsize", 1)
    monkeypatch.setattr(RAW_FILES, "maxsize", 1)
    sources = [HDF5DatasetSource(p, "x", (10,), np.float64) for p in paths]
    for _ in range(2):
        for i, source in enumerate(sources):
            np.testing.assert_array_equal(source[2:5], np.arange(2.0, 5.0) + 100 * i)
            # Contiguous rows are read with preadv through a descriptor of the file;
            # HDF5 is opened (once a file) to find where they lie.
            assert len(RAW_FILES) == 1 and str(paths[i]) in RAW_FILES
            assert len(HDF5_FILES) == 1
