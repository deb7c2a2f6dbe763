"""A bank of names to give objects: person names in several languages, brand-like names, toy nicknames.

Person names come from faker's first-name lists (one seeded faker per
locale, via `seed_instance`; nothing is seeded globally). Brand-like names
and nicknames are composed from parts. Non-ASCII names are included on
purpose ("Zoë", "太郎", "민준"). The bank is deterministic given its seed.

Every name starts and ends with a letter or a digit (a combining mark may
follow the last one): punctuation at a phrase's edge is then never part of
a name, so the phrase decoder can drop it ("This one is Юлий, remember
that." names `Юлий`). Names that do not (a faker name with a stray mark)
are left out of the bank.
"""

from __future__ import annotations

import unicodedata
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from toolkit.errors import LanguageError

LOCALES = ("en_US", "ja_JP", "fr_FR", "de_DE", "es_ES", "it_IT", "zh_CN", "ko_KR", "pt_BR", "ru_RU")
NAME_KINDS = ("person", "brand", "nickname")

_NICK_HEADS = (
    "Maru",
    "Kaki",
    "Rainbow",
    "Mochi",
    "Pochi",
    "Choco",
    "Fluffy",
    "Sunny",
    "Bubbles",
    "Coco",
    "Momo",
    "Pico",
    "Taro",
    "Hana",
    "Kuro",
    "Shiro",
    "Sora",
    "Puff",
    "Biscuit",
    "Pumpkin",
    "Ziggy",
    "Noodle",
    "Pepper",
    "Cookie",
    "Tofu",
    "Nori",
    "Kiwi",
    "Sprinkle",
    "Waffle",
    "Pudding",
    "Bean",
    "Doodle",
)
_NICK_TAILS_SPACED = ("chan", "kun", "san", "tan", "Shoyu", "Jr", "the Great", "Boo", "Muffin", "Drop")
_NICK_TAILS_JOINED = ("Pup", "Bear", "Bun", "Pop", "Star", "Kitty", "Bean", "Paws", "Belly", "Cake")
_BRAND_HEADS = (
    "Zen",
    "Lumi",
    "Vora",
    "Nexo",
    "Tri",
    "Aqua",
    "Mira",
    "Sol",
    "Kira",
    "Oro",
    "Velo",
    "Cora",
    "Fuji",
    "Hoku",
    "Alta",
    "Brio",
    "Delta",
    "Eko",
    "Gala",
    "Inno",
)
_BRAND_TAILS = (
    "x",
    "ra",
    "lia",
    "tech",
    "ko",
    "mo",
    "va",
    "on",
    "ix",
    "ity",
    "mart",
    "sonic",
    "ville",
    "lux",
)
_BRAND_WORDS = ("Cola", "Foods", "Home", "Toys", "Works", "Fresh", "Pure", "Max")
# Hand-picked non-ASCII names so every bank has some, whatever faker ships.
_CURATED = (
    "Zoë",
    "Chloé",
    "José",
    "Jürgen",
    "Björn",
    "Søren",
    "Amélie",
    "François",
    "Łucja",
    "Ñusta",
    "太郎",
    "花子",
    "はなこ",
    "ぽち",
    "ミケ",
    "小明",
    "민준",
    "서연",
    "Ólafur",
    "Çağla",
)


@dataclass(frozen=True)
class BankedName:
    name: str
    kind: str
    source: str


class NameBank:
    """A fixed, seeded pool of names; `sample` draws names unique within one scene."""

    def __init__(
        self, seed: int = 0, *, per_locale: int = 30, brands: int = 60, nicknames: int = 120
    ) -> None:
        rng = np.random.default_rng(seed)
        entries: dict[str, BankedName] = {}
        for item in (*_person_names(seed, per_locale), *_composed(rng, brands, nicknames), *_curated()):
            if has_clean_edges(item.name):
                entries.setdefault(item.name, item)
        self._entries = tuple(entries.values())
        self._names = tuple(e.name for e in self._entries)

    @classmethod
    def from_rng(cls, rng: np.random.Generator) -> NameBank:
        return cls(seed=int(rng.integers(2**31)))

    def __len__(self) -> int:
        return len(self._names)

    @property
    def names(self) -> tuple[str, ...]:
        return self._names

    @property
    def entries(self) -> tuple[BankedName, ...]:
        return self._entries

    def counts(self) -> dict[str, int]:
        out = dict.fromkeys(NAME_KINDS, 0)
        for e in self._entries:
            out[e.kind] += 1
        return out

    def sample(self, rng: np.random.Generator, k: int, *, exclude: Iterable[str] = ()) -> list[str]:
        """`k` distinct names, none of them in `exclude`."""
        banned = set(exclude)
        pool = [n for n in self._names if n not in banned]
        if k > len(pool):
            raise LanguageError(f"name bank has {len(pool)} free names, {k} were asked for")
        picks = rng.choice(len(pool), size=k, replace=False)
        return [pool[int(i)] for i in picks]


def has_clean_edges(name: str) -> bool:
    """The name starts with a letter or digit and ends with one (or a combining mark after one)."""
    if not name or name != name.strip():
        return False
    return unicodedata.category(name[0])[0] in "LN" and unicodedata.category(name[-1])[0] in "LNM"


def _person_names(seed: int, per_locale: int) -> list[BankedName]:
    from faker import Faker

    out: list[BankedName] = []
    for offset, locale in enumerate(LOCALES):
        fake = Faker(locale)
        fake.seed_instance(seed * 1000 + offset)
        found: dict[str, None] = {}
        # Some locales have short lists: stop trying after a bounded number of draws.
        for _ in range(per_locale * 5):
            if len(found) >= per_locale:
                break
            found.setdefault(str(fake.first_name()).strip(), None)
        out.extend(BankedName(n, "person", locale) for n in found if n)
    return out


def _composed(rng: np.random.Generator, brands: int, nicknames: int) -> list[BankedName]:
    out: dict[str, BankedName] = {}
    for _ in range(nicknames * 20):
        if sum(e.kind == "nickname" for e in out.values()) >= nicknames:
            break
        name = _nickname(rng)
        out.setdefault(name, BankedName(name, "nickname", "composed"))
    for _ in range(brands * 20):
        if sum(e.kind == "brand" for e in out.values()) >= brands:
            break
        name = _brand(rng)
        out.setdefault(name, BankedName(name, "brand", "composed"))
    return list(out.values())


def _nickname(rng: np.random.Generator) -> str:
    head = _NICK_HEADS[int(rng.integers(len(_NICK_HEADS)))]
    if rng.random() < 0.5:
        return f"{head} {_NICK_TAILS_SPACED[int(rng.integers(len(_NICK_TAILS_SPACED)))]}"
    return head + _NICK_TAILS_JOINED[int(rng.integers(len(_NICK_TAILS_JOINED)))]


def _brand(rng: np.random.Generator) -> str:
    stem = (
        _BRAND_HEADS[int(rng.integers(len(_BRAND_HEADS)))]
        + _BRAND_TAILS[int(rng.integers(len(_BRAND_TAILS)))]
    )
    if rng.random() < 0.3:
        return f"{stem} {_BRAND_WORDS[int(rng.integers(len(_BRAND_WORDS)))]}"
    return stem


def _curated() -> list[BankedName]:
    return [BankedName(n, "person", "curated") for n in _CURATED]
