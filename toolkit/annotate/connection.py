"""A Label Studio server through `label-studio-sdk`, every failure an AnnotationError.

`connect` checks the server and the token at once (`whoami`), so a command fails before it
touches anything: no server at the URL, a token it refuses, or an answer that is not Label
Studio's. Error messages carry the status and Label Studio's own detail, never request or
response headers (the SDK's ApiError prints response headers, which hold a session cookie), and
pass through `redact`.
"""

from __future__ import annotations

import contextlib
import json
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from toolkit.annotate.credentials import Credentials, redact
from toolkit.errors import AnnotationError

if TYPE_CHECKING:
    from label_studio_sdk import LabelStudio

log = logging.getLogger(__name__)

TIMEOUT_S = 60.0
MARKER = "nametk-project:"


@dataclass(frozen=True)
class Project:
    id: int
    title: str
    description: str
    label_config: str


class Connection:
    """A signed-in client of one Label Studio server; use `connect`."""

    def __init__(self, client: LabelStudio, credentials: Credentials, user: dict[str, Any]) -> None:
        self._client = client
        self.credentials = credentials
        self.user = user

    @property
    def url(self) -> str:
        return self.credentials.url

    @contextlib.contextmanager
    def calls(self, what: str) -> Iterator[None]:
        """Turn the SDK's and the network's failures during `what` into an AnnotationError."""
        with _translated(self.credentials, what):
            yield

    # ---- projects -------------------------------------------------------------------------------

    def find_project(self, marker: str) -> Project | None:
        """The project whose description holds `marker` (the line push writes), or None."""
        with self.calls("listing projects"):
            raw: Any
            for raw in self._client.projects.list(page_size=100):
                description = raw.description or ""
                if marker in description.splitlines():
                    return Project(int(raw.id or 0), raw.title or "", description, raw.label_config or "")
        return None

    def create_project(self, *, title: str, description: str, label_config: str) -> Project:
        with self.calls(f"creating project {title!r}"):
            raw = self._client.projects.create(
                title=title, description=description, label_config=label_config
            )
        return Project(int(raw.id or 0), title, description, label_config)

    def update_config(self, project: Project, label_config: str) -> None:
        with self.calls(f"updating the labeling config of project {project.id}"):
            self._client.projects.update(id=project.id, label_config=label_config)

    def ensure_local_storage(self, project: Project, path: str) -> None:
        """A local-files import storage for `path` (absolute, under the server's document root)."""
        with self.calls(f"listing the storages of project {project.id}"):
            found = self._client.import_storage.local.list(project=project.id)
        if any((s.path or "") == path for s in found):
            return
        with self.calls(f"adding local-files storage {path} to project {project.id}"):
            self._client.import_storage.local.create(
                project=project.id, path=path, use_blob_urls=True, title=f"nametk {path}"[:256]
            )

    # ---- tasks and predictions ------------------------------------------------------------------

    def tasks(self, project: Project) -> list[dict[str, Any]]:
        """Every task of the project as {id, data}."""
        with self.calls(f"listing the tasks of project {project.id}"):
            found: list[Any] = list(self._client.tasks.list(project=project.id, page_size=100))
        return [{"id": int(t.id or 0), "data": dict(t.data or {})} for t in found]

    def import_tasks(self, project: Project, tasks: list[dict[str, Any]]) -> list[int]:
        with self.calls(f"importing {len(tasks)} tasks into project {project.id}"):
            answer: Any = self._client.projects.import_tasks(
                id=project.id, request=tasks, return_task_ids=True  # type: ignore[arg-type]
            )
        return [int(i) for i in (answer.task_ids or [])]

    def update_task(self, task_id: int, data: dict[str, Any]) -> None:
        with self.calls(f"updating task {task_id}"):
            self._client.tasks.update(id=str(task_id), data=data)

    def predictions(self, project: Project) -> list[dict[str, Any]]:
        with self.calls(f"listing the predictions of project {project.id}"):
            found = self._client.predictions.list(project=project.id)
        return [
            {
                "id": int(p.id or 0),
                "task": int(p.task or 0),
                "model_version": p.model_version or "",
                "result": list(p.result or []),
            }
            for p in found
        ]

    def create_prediction(
        self, task_id: int, *, model_version: str, result: list[dict[str, Any]], score: float | None
    ) -> None:
        with self.calls(f"adding a prediction to task {task_id}"):
            if score is None:
                self._client.predictions.create(task=task_id, model_version=model_version, result=result)
            else:
                self._client.predictions.create(
                    task=task_id, model_version=model_version, result=result, score=score
                )

    def delete_prediction(self, prediction_id: int) -> None:
        with self.calls(f"deleting prediction {prediction_id}"):
            self._client.predictions.delete(id=prediction_id)

    # ---- annotations ----------------------------------------------------------------------------

    def annotate(self, task_id: int, result: list[dict[str, Any]]) -> int:
        """Submit an annotation as this connection's user (what the browser's Submit does)."""
        with self.calls(f"annotating task {task_id}"):
            return int(self._client.annotations.create(id=task_id, result=result).id or 0)

    def update_annotation(self, annotation_id: int, result: list[dict[str, Any]]) -> None:
        with self.calls(f"updating annotation {annotation_id}"):
            self._client.annotations.update(id=annotation_id, result=result)

    def export(self, project: Project) -> Any:
        """The project's JSON export (annotated tasks with their annotations and relations), parsed."""
        with self.calls(f"exporting project {project.id}"):
            raw = b"".join(self._client.projects.exports.download_sync(project.id, export_type="JSON"))
        try:
            return json.loads(raw)
        except ValueError as exc:
            raise AnnotationError(
                f"the export of project {project.id} at {self.url} is not JSON: {exc}"
            ) from None

    def users(self) -> dict[int, str]:
        """User id -> the name a pull files their annotations under (email, else username)."""
        with self.calls("listing users"):
            return {
                int(u.id or 0): (u.email or u.username or f"user-{u.id}") for u in self._client.users.list()
            }

    def invite_url(self) -> str:
        """The sign-up link for annotators (Label Studio's invite link of this organization)."""
        with self.calls("getting the invite link"):
            response = self._client._client_wrapper.httpx_client.request("api/invite", method="GET")
            response.raise_for_status()
        return f"{self.url}{response.json()['invite_url']}"


def _detail(body: Any) -> str:
    if isinstance(body, dict):
        parts = [str(body.get("detail") or "")]
        if body.get("validation_errors"):
            parts.append(json.dumps(body["validation_errors"], ensure_ascii=False))
        return "; ".join(p for p in parts if p)[:800]
    return str(body)[:800]


@contextlib.contextmanager
def _translated(credentials: Credentials, what: str) -> Iterator[None]:
    import httpx
    from label_studio_sdk.core.api_error import ApiError

    url = credentials.url
    try:
        yield
    except ApiError as exc:
        if exc.status_code in (401, 403):
            message = (
                f"Label Studio at {url} refused the token while {what} (HTTP {exc.status_code}): "
                f"check {('NAMETK_LS_TOKEN or the credentials file')}"
            )
        else:
            message = (
                f"Label Studio at {url} answered HTTP {exc.status_code} while {what}: {_detail(exc.body)}"
            )
        raise AnnotationError(redact(message, credentials.secrets())) from None
    except httpx.HTTPStatusError as exc:
        message = f"Label Studio at {url} answered HTTP {exc.response.status_code} while {what}"
        raise AnnotationError(redact(message, credentials.secrets())) from None
    except (httpx.ConnectError, httpx.ConnectTimeout) as exc:
        raise AnnotationError(
            f"no Label Studio answers at {url} ({type(exc).__name__}) while {what}: start one with "
            "`nametk annotate serve`, or give the URL of yours with --url"
        ) from None
    except httpx.HTTPError as exc:
        message = f"talking to Label Studio at {url} failed while {what}: {type(exc).__name__}: {exc}"
        raise AnnotationError(redact(message, credentials.secrets())) from None
    except ValueError as exc:  # the SDK's parse errors: an answer that is not Label Studio's
        message = f"Label Studio at {url} sent an answer that cannot be read while {what}: {exc}"
        raise AnnotationError(redact(message[:800], credentials.secrets())) from None


def connect(credentials: Credentials, *, timeout_s: float = TIMEOUT_S) -> Connection:
    """Sign in (the SDK reads a legacy token or a personal access token) and check it with whoami."""
    from label_studio_sdk import LabelStudio

    with _translated(credentials, "signing in"):
        client = LabelStudio(base_url=credentials.url, api_key=credentials.token, timeout=timeout_s)
        me = client.users.whoami()
    user = {"id": int(me.id or 0), "email": me.email or "", "username": me.username or ""}
    return Connection(client, credentials, user)
