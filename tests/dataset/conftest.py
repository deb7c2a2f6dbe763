"""A tiny reference dataset shared by the dataset tests (4 scenes, 2 views, 160x120)."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest

from toolkit.dataset.config import DatagenConfig
from toolkit.dataset.generate import generate_dataset
from toolkit.executor import SerialExecutor

TINY = DatagenConfig(scenes=4, per_scene=4, seed=3, views=2, width=160, height=120, scenes_per_shard=1)


@pytest.fixture(scope="session")
def reference_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("reference") / "data"
    with SerialExecutor() as executor:
        generate_dataset(TINY, root, executor=executor, progress=False)
    return root


def digest(root: Path) -> dict[str, Any]:
    """Every file of a dataset: parquet tables by content, other files by SHA-256."""
    out: dict[str, Any] = {}
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = path.relative_to(root).as_posix()
        if path.suffix == ".parquet":
            out[rel] = pq.read_table(path).to_pylist()
        else:
            out[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out
