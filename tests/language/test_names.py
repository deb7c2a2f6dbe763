"""The name bank: several languages, composed nicknames and brands, seeded, unique per scene."""

from __future__ import annotations

import numpy as np
import pytest

from toolkit.errors import LanguageError
from toolkit.language.names import LOCALES, NameBank


@pytest.fixture(scope="module")
def bank() -> NameBank:
    return NameBank(0)


def test_bank_mixes_kinds_and_scripts(bank: NameBank) -> None:
    counts = bank.counts()
    assert counts["person"] >= 200 and counts["brand"] >= 40 and counts["nickname"] >= 100
    sources = {e.source for e in bank.entries if e.kind == "person"}
    assert set(LOCALES) <= sources
    assert sum(not n.isascii() for n in bank.names) >= 60
    assert {"Zoë", "太郎"} <= set(bank.names)
    assert any(" " in n for n in bank.names if bank.entries[bank.names.index(n)].kind == "nickname")


def test_same_seed_same_bank_other_seed_other_bank(bank: NameBank) -> None:
    assert NameBank(0).names == bank.names
    assert NameBank(1).names != bank.names


def test_samples_are_unique_and_respect_exclusions(bank: NameBank) -> None:
    rng = np.random.default_rng(0)
    names = bank.sample(rng, 10, exclude=["Zoë"])
    assert len(set(names)) == 10 and "Zoë" not in names
    with pytest.raises(LanguageError, match="free names"):
        bank.sample(rng, len(bank) + 1)
