"""The [manipulation] table: the matcher's rule and scorer, checked before any trial runs."""

from __future__ import annotations

import pytest

from toolkit.errors import ConfigError
from toolkit.trials.pipeline import MATCH_SCORERS, parse_pipeline


def test_the_pipeline_offers_the_matchers_scorers() -> None:
    from toolkit.matcher.matching import SCORERS

    assert MATCH_SCORERS == SCORERS


def test_match_scorer_defaults_to_cosine_with_colour_and_takes_the_papers_svm() -> None:
    assert parse_pipeline("", source="t.toml").manipulation.match_scorer == "cosine+colour"
    chosen = parse_pipeline('[manipulation]\nmatch_scorer = "cosine"\n', source="t.toml")
    assert chosen.manipulation.match_scorer == "cosine"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[manipulation]\nmatch_scorer = "knn"\n',
         r"match_scorer must be one of svm, cosine, svm\+colour, cosine\+colour, got 'knn'"),
        ('[manipulation]\nmatch_rule = "first"\n', r"match_rule must be one of most_matched, threshold"),
    ],
)
def test_bad_manipulation_settings_are_config_errors(text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_pipeline(text, source="t.toml")
