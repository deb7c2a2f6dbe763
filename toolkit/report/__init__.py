"""Reports of an evaluation (Markdown + self-contained HTML) and regression checks against a baseline."""
