"""The SQLite memory of named objects: persistence, name normalisation, rename, forget, limits."""

from __future__ import annotations

import unicodedata
from pathlib import Path

import numpy as np
import pytest

from toolkit.errors import MatcherError
from toolkit.matcher.memory import ObjectMemory, normalise_name
from toolkit.perception.crops import ObjectCrop


def make_crop(value: int) -> ObjectCrop:
    rng = np.random.default_rng(value)
    rgb = rng.integers(0, 255, size=(20, 20, 3), dtype=np.uint8)
    depth = np.full((20, 20), 0.8 + value / 100, dtype=np.float32)
    mask = np.zeros((20, 20), dtype=bool)
    mask[5:15, 4:16] = True
    return ObjectCrop(rgb=rgb, depth_m=depth, mask=mask, box_xyxy=(10.0, 12.0, 22.0, 30.0),
                      size_m=(0.05, 0.08))


def test_memory_persists_across_reopen_and_normalises_names(tmp_path: Path) -> None:
    path = tmp_path / "memory" / "objects.sqlite"
    with ObjectMemory(path) as memory:
        memory.add_view("  Maru Chan ", make_crop(1), embedding=np.ones(4, np.float32), model_id="m1",
                        metadata={"view": "front"})
        memory.add_view("maru   chan", make_crop(2))
    with ObjectMemory(path) as memory:
        assert "maru chan" in memory and "MARU CHAN" in memory
        assert memory.names() == ["Maru Chan"]
        views = memory.views("Maru chan")
        assert [v.metadata for v in views] == [{"view": "front"}, {}]
        np.testing.assert_array_equal(views[0].crop.rgb, make_crop(1).rgb)
        np.testing.assert_array_equal(views[1].crop.mask, make_crop(2).mask)
        assert views[0].crop.box_xyxy == (10.0, 12.0, 22.0, 30.0)
        assert views[0].model_id == "m1" and views[1].embedding is None
        np.testing.assert_array_equal(views[0].embedding, np.ones(4, np.float32))


def test_nfc_and_nfd_spellings_are_one_name(tmp_path: Path) -> None:
    nfc, nfd = unicodedata.normalize("NFC", "Zoë"), unicodedata.normalize("NFD", "Zoë")
    assert nfc != nfd and normalise_name(nfc) == normalise_name(nfd)
    with ObjectMemory(tmp_path / "m.sqlite") as memory:
        memory.add_view(nfd, make_crop(1))
        assert nfc in memory
        assert len(memory.views(nfc)) == 1


def test_rename_and_forget(tmp_path: Path) -> None:
    with ObjectMemory(tmp_path / "m.sqlite") as memory:
        memory.add_view("Rex", make_crop(1))
        memory.add_view("Rex", make_crop(2))
        memory.add_view("太郎", make_crop(3))
        memory.rename("rex", "T-Rex")
        assert "Rex" not in memory and len(memory.views("t-rex")) == 2
        with pytest.raises(MatcherError, match="already in the memory"):
            memory.rename("T-Rex", "太郎")
        memory.forget("太郎")
        assert memory.names() == ["T-Rex"]
        with pytest.raises(MatcherError, match="no object named"):
            memory.forget("太郎")
        with pytest.raises(MatcherError, match="no object named"):
            memory.views("nobody")
        count = memory.db.execute("SELECT COUNT(*) FROM views").fetchone()[0]
        assert count == 2  # the forgotten object's view went with it


def test_at_most_max_views_are_kept_newest_first(tmp_path: Path) -> None:
    with ObjectMemory(tmp_path / "m.sqlite", max_views=4) as memory:
        for k in range(6):
            memory.add_view("cup", make_crop(k))
        kept = memory.views("cup")
        assert len(kept) == 4
        np.testing.assert_array_equal(kept[0].crop.rgb, make_crop(2).rgb)


def test_close_twice_is_harmless_and_use_after_close_is_an_error(tmp_path: Path) -> None:
    memory = ObjectMemory(tmp_path / "m.sqlite")
    memory.close()
    memory.close()
    with pytest.raises(MatcherError, match="closed"):
        memory.names()


def test_bad_names_and_files_give_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(MatcherError, match="empty object name"):
        normalise_name("   ")
    bad = tmp_path / "not_a_db.sqlite"
    bad.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(MatcherError, match="not a usable object memory"):
        ObjectMemory(bad)
    with ObjectMemory(":memory:") as memory, pytest.raises(MatcherError, match="JSON"):
        memory.add_view("x", make_crop(0), metadata={"bad": object()})
