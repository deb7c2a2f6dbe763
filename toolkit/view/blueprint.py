"""The layout a trial's recording opens with (a Rerun blueprint, sent with the recording).

Left, the cameras: the view the instruction was written for (the one the model used in a
manipulation trial) large, with its boxes; below it its depth, the other views and the
execution film. Right: the 3D scene (camera frustums with their images, point clouds, the end
effector), the time series (joints, matcher scores), and the text (instruction and outcome side
by side; I-MDETR's output, the event log and the trial's summary in tabs).

Rerun keeps one blueprint per application id, so the application id names the layout: the
trial's kind, its instruction's view and its other cameras (`application_id`, e.g.
`nametk manipulation: right view`, `nametk naming: front view [back left right]`); the viewer
groups a run's recordings by it, each named by its trial id, condition and outcome. The layout
depends on nothing else (a tab with no data, such as the matcher's scores of a trial without
names, stays empty), so one blueprint serves every recording of its application id and is sent
once, with the first (`toolkit.view.playback.play`). One per recording would not only be
redundant: every `send_blueprint` call makes a blueprint stream whose 2 threads and ~1 MB stay
allocated for the life of the process (rerun-sdk 0.46.1, measured: 405 threads after 200 calls).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from toolkit.view import entities

if TYPE_CHECKING:
    import rerun.blueprint as rrb

    from toolkit.view.rerun_log import TrialHeader


def application_id(header: TrialHeader) -> str:
    """The Rerun application id of a trial's recording: its layout's name (module docstring)."""
    others = [v for v in header.views if v != header.model_view]
    name = f"nametk {header.kind}: {header.model_view or 'no'} view"
    # Rerun 0.46 keeps letters, digits, spaces and `_-[]:` in an application id (it rewrites others).
    return f"{name} [{' '.join(others)}]" if others else name


def trial_blueprint(header: TrialHeader) -> rrb.Blueprint:
    """The blueprint of a trial's application id: it reads only the kind, the instruction's view
    and the views (what `application_id` names); the execution film of manipulation trials."""
    import rerun.blueprint as rrb

    def camera_view(view: str, name: str) -> rrb.Spatial2DView:
        return rrb.Spatial2DView(
            origin=entities.camera(view), contents=["+ $origin/**", "- $origin/depth"], name=name
        )

    model = header.model_view
    small: list[rrb.View] = []
    if model:
        small.append(
            rrb.Spatial2DView(
                origin=entities.camera(model), contents=["+ $origin/depth"], name=f"{model} depth"
            )
        )
    small += [camera_view(v, v) for v in header.views if v != model]
    if header.kind == "manipulation" and model:
        small.append(rrb.Spatial2DView(origin=entities.execution(model), name=f"{model} execution"))
    cameras: list[rrb.Container | rrb.View] = []
    if model:
        cameras.append(camera_view(model, f"{model}: the instruction's view"))
    if small:
        cameras.append(rrb.Horizontal(*small))

    right: list[rrb.Container | rrb.View] = [
        rrb.Spatial3DView(origin=entities.WORLD, name="3D"),
        rrb.Tabs(
            rrb.TimeSeriesView(origin=entities.JOINT_POSITIONS, name="joint positions"),
            rrb.TimeSeriesView(origin=entities.JOINT_VELOCITIES, name="joint velocities"),
            rrb.TimeSeriesView(origin=entities.MATCHER_PLOTS, name="matcher scores"),
        ),
        rrb.Horizontal(
            rrb.TextDocumentView(origin=entities.INSTRUCTION, name="instruction"),
            rrb.TextDocumentView(origin=entities.OUTCOME, name="outcome"),
        ),
        rrb.Tabs(
            rrb.TextDocumentView(origin=entities.IMDETR, name="I-MDETR"),
            rrb.TextLogView(origin=entities.EVENTS, name="events"),
            rrb.TextDocumentView(origin=entities.SUMMARY, name="summary"),
        ),
    ]
    layout = rrb.Horizontal(
        rrb.Vertical(*cameras, row_shares=[3.0, 1.5][: len(cameras)]),
        rrb.Vertical(*right, row_shares=[3.0, 2.0, 1.2, 2.0]),
        column_shares=[3.0, 2.0],
    )
    return rrb.Blueprint(
        layout,
        rrb.TimePanel(timeline=entities.LOG_TIME),
        rrb.SelectionPanel(state="collapsed"),
        collapse_panels=False,
    )
