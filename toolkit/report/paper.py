"""The paper's published results, as counts, so a report can put them beside ours.

Table I (simulation, Sec. IV-C) and Table II (real robot, Sec. IV-D) of
Nishikawa et al., "Naming Objects for Vision-and-Language Manipulation".
Counts, not percentages, so that the same `Rate` (with its interval) renders
both sides. The paper's naming SR is counted per instruction: an instruction
of the with-naming condition whose names were all named successfully.

Percentages are recomputed from the counts. Two printed in the paper differ:
63.0 for 157/249 (63.05, rounding) and 70.1 for 176/249 (70.68: a misprint of
70.7, or of the count); the reports show 63.1 and 70.7.
"""

from __future__ import annotations

from toolkit.evaluate.statistics import Rate

# (condition, subset) -> metric -> Rate; the metrics of the manipulation process unless named "naming SR".
TABLE_I: dict[tuple[str, str], dict[str, Rate]] = {
    ("without_naming", "all"): {
        "ICR": Rate(286, 300), "PR": Rate(216, 300), "BR": Rate(171, 300), "SR": Rate(171, 300),
    },
    ("without_naming", "unambiguous"): {
        "ICR": Rate(237, 249), "PR": Rate(178, 249), "BR": Rate(157, 249), "SR": Rate(155, 249),
    },
    ("without_naming", "ambiguous"): {
        "ICR": Rate(49, 51), "PR": Rate(38, 51), "BR": Rate(14, 51), "SR": Rate(16, 51),
    },
    ("with_naming", "all"): {
        "naming SR": Rate(295, 300),
        "ICR": Rate(282, 300), "PR": Rate(251, 300), "BR": Rate(208, 300), "SR": Rate(209, 300),
    },
    ("with_naming", "unambiguous"): {
        "naming SR": Rate(246, 249),
        "ICR": Rate(235, 249), "PR": Rate(213, 249), "BR": Rate(176, 249), "SR": Rate(177, 249),
    },
    ("with_naming", "ambiguous"): {
        "naming SR": Rate(49, 51),
        "ICR": Rate(47, 51), "PR": Rate(38, 51), "BR": Rate(32, 51), "SR": Rate(32, 51),
    },
}

TABLE_II_REAL_ROBOT = {"naming SR": Rate(19, 20), "SR": Rate(9, 20)}
