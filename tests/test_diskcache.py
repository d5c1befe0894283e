"""tibrick.diskcache's array entries: what is stored is what is read, and anything else is a miss."""
from __future__ import annotations

import numpy as np
import pytest

from tibrick import diskcache


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("TIBRICK_CACHE_DIR", str(tmp_path))
    return tmp_path


def test_arrays_come_back_as_stored(cache):
    arrays = {"a": np.arange(7, dtype=np.int32), "b": np.linspace(0, 1, 12).reshape(3, 4)[:, ::2],
              "c": np.zeros((0, 3)), "d": np.float64(2.5), "e": np.array([True, False])}
    diskcache.put_arrays("kind", "k1", arrays)
    got = diskcache.get_arrays("kind", "k1")
    assert list(got) == list(arrays)
    for name, a in arrays.items():
        assert got[name].dtype == np.asarray(a).dtype and got[name].shape == np.shape(a)
        assert np.array_equal(got[name], a), name
    got["a"][0] = 9                                     # the arrays are the caller's own
    assert diskcache.get_arrays("kind", "k1")["a"][0] == 0


def test_a_missing_truncated_or_foreign_entry_is_a_miss(cache):
    assert diskcache.get_arrays("kind", "none") is None
    diskcache.put_arrays("kind", "k", {"a": np.arange(1000.0)})
    f = cache / "kind" / ("k" + diskcache.ARRAYS_SUFFIX)
    data = f.read_bytes()
    f.write_bytes(data[:-8])                            # cut short
    assert diskcache.get_arrays("kind", "k") is None
    f.write_bytes(data.replace(b'"version": %d' % diskcache.VERSION, b'"version": -1', 1))
    assert diskcache.get_arrays("kind", "k") is None
    f.write_bytes(b"not json\n" + data)
    assert diskcache.get_arrays("kind", "k") is None


def test_object_arrays_are_not_stored_and_no_file_is_left(cache):
    diskcache.put_arrays("kind", "k", {"a": np.array([{"x": 1}], dtype=object)})
    assert diskcache.get_arrays("kind", "k") is None
    assert list((cache / "kind").iterdir()) == []


def test_entries_of_the_earlier_npz_format_go_at_the_next_write(cache):
    folder = cache / "kind"
    folder.mkdir()
    np.savez(folder / "old.npz", _version=np.int64(diskcache.VERSION), a=np.arange(3))
    diskcache.put_arrays("kind", "new", {"a": np.arange(3)})
    assert sorted(p.name for p in folder.iterdir()) == ["new" + diskcache.ARRAYS_SUFFIX]


def test_off_stores_and_reads_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("TIBRICK_CACHE_DIR", "off")
    diskcache.put_arrays("kind", "k", {"a": np.arange(3)})
    assert diskcache.get_arrays("kind", "k") is None
