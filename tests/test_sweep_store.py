"""The sweep's record: every row flushed as it arrives, fsynced in groups and when the store closes."""
from __future__ import annotations

import json

import pytest

from birthsim.batch import store


def _row(i):
    return {"id": f"r{i:03d}", "status": "ok", "value": i / 7}


def test_rows_readable_at_once_and_fsynced_in_groups(tmp_path, monkeypatch):
    calls = []
    real = store.os.fsync
    monkeypatch.setattr(store.os, "fsync", lambda fd: (calls.append(fd), real(fd)))
    monkeypatch.setattr(store, "SYNC_S", 1e9)            # only the row count triggers a sync here
    n = 2 * store.SYNC_ROWS + 3
    with store.Store(tmp_path) as st:
        before = len(calls)
        for i in range(n):
            st.append(_row(i))
            # flushed: another reader sees the row at once (a killed sweep keeps it)
            assert store.read(tmp_path / store.RESULTS)[f"r{i:03d}"]["value"] == i / 7
        assert len(calls) - before == n // store.SYNC_ROWS == 2
    assert len(calls) - before == 3                      # the rest on close
    lines = (tmp_path / store.RESULTS).read_text().splitlines()
    assert [json.loads(x)["id"] for x in lines] == [f"r{i:03d}" for i in range(n)]


def test_fsync_after_sync_s(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(store.os, "fsync", lambda fd: calls.append(fd))
    clock = iter([0.0, 0.1, 0.2, 5.0, 5.1, 5.2, 5.3])
    monkeypatch.setattr(store.time, "monotonic", lambda: next(clock))
    with store.Store(tmp_path) as st:                 # 0.0: opened
        calls.clear()
        st.append(_row(0))                             # 0.1: not yet
        st.append(_row(1))                             # 0.2
        assert calls == []
        st.append(_row(2))                             # 5.0: SYNC_S passed
        assert len(calls) == 1                         # (5.1: the sync's time stamp)
        st.append(_row(3))                             # 5.2
        assert len(calls) == 1
    assert len(calls) == 2


def test_interrupt_syncs_what_was_written(tmp_path, monkeypatch):
    calls = []
    real = store.os.fsync
    monkeypatch.setattr(store.os, "fsync", lambda fd: (calls.append(fd), real(fd)))
    monkeypatch.setattr(store, "SYNC_S", 1e9)
    with pytest.raises(KeyboardInterrupt):
        with store.Store(tmp_path) as st:
            calls.clear()
            st.append(_row(0))
            raise KeyboardInterrupt
    assert len(calls) == 1 and list(store.read(tmp_path / store.RESULTS)) == ["r000"]
