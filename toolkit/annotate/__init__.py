"""Annotation in Label Studio: a local server, labeling configs, push, pull, agreement, labels.

server.py       `nametk annotate serve | stop`: Label Studio in its own virtual environment,
                headless, SQLite in a data dir, bound to 127.0.0.1
credentials.py  the URL and token (environment, or a config file of mode 0600)
connection.py   the SDK client, with every failure turned into an AnnotationError
configs.py      the labeling configs of annotations/ and the names of their tags
offsets.py      text offsets at Label Studio's boundary
results.py      Label Studio results <-> typed labels (percent boxes <-> pixel xyxy)
schema.py       the versioned schema of what a pull writes
sources.py      what a push sends: tasks from a run folder or a dataset
push.py / pull.py
store.py        annotations/<run>/: one append-only revision log per annotator
collection.py   collected instructions -> rows for `nametk data import`
agreement.py    Cohen's and Fleiss' kappa, span F1, box IoU between annotators
labels.py       annotations as the evaluator's truth
"""
