"""Two tabs on one object's labels, and an autosave on a full disk: nothing is lost unless the
person chooses so (an in-process viser server, as in test_studio_app)."""

from __future__ import annotations

import errno
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from grasp_studio.objects import load_labels
from grasp_studio.safe_files import FileWriteError
from grasp_studio.studio import session as session_module
from grasp_studio.studio.label_state import backups
from grasp_studio.studio.server import Studio
from grasp_studio.studio.view import ClientView
from tests.studio_client import offline_client
from tests.test_studio_app import studio  # noqa: F401  (the fixture)


def _open(studio: Studio) -> ClientView:  # noqa: F811
    client_id = max(studio.views, default=100) + 1
    view = ClientView(studio, offline_client(studio.server, client_id))
    studio.views[client_id] = view
    view.start()
    assert view.wait_applied(view.session.generation)
    return view


@pytest.fixture
def tabs(studio: Studio) -> Iterator[tuple[ClientView, ClientView]]:  # noqa: F811
    a, b = _open(studio), _open(studio)
    yield a, b
    for view in (a, b):
        view.close()
        studio.views.pop(view.client.client_id, None)


def _paint(view: ClientView, start: int, stop: int) -> np.ndarray:
    view.session.labels.apply(np.arange(start, stop), True)
    return view.session.labels.labels.copy()


def _saved_labels(path: Path) -> np.ndarray:
    return load_labels(path).labels


def test_a_second_tab_saving_is_asked_and_previous_versions_are_kept(
    tabs: tuple[ClientView, ClientView], monkeypatch: pytest.MonkeyPatch
) -> None:
    a, b = tabs
    messages: list[tuple[str, str]] = []
    for view in tabs:
        monkeypatch.setattr(view, "notify", lambda t, body, **_: messages.append((t, body)))
    path = a.session.label_path()
    assert b.session.label_path() == path
    mine_a = _paint(a, 0, 100)
    a.label_files.save()
    assert np.array_equal(_saved_labels(path), mine_a)

    # Tab B loaded the object before A saved: its save asks instead of overwriting.
    mine_b = _paint(b, 200, 300)
    b.label_files.save()
    assert b.label_files.conflict is not None and np.array_equal(_saved_labels(path), mine_a)
    copy = b.label_files.resolve("copy", None)
    assert copy is not None and copy != path and np.array_equal(_saved_labels(copy), mine_b)
    assert np.array_equal(_saved_labels(path), mine_a) and b.label_files.conflict is None

    # A saves again (its own version: no question), then B keeps its labels on purpose.
    mine_a2 = _paint(a, 100, 150)
    a.label_files.save()
    b.label_files.save()
    assert b.label_files.conflict is not None
    assert b.label_files.resolve("keep mine", None) == path
    assert np.array_equal(_saved_labels(path), mine_b)
    kept = [_saved_labels(p) for p in backups(path)]
    assert any(np.array_equal(k, mine_a) for k in kept)  # not only the last one
    assert any(np.array_equal(k, mine_a2) for k in kept)

    # A now sees B's file as changed: reloading takes it, and Undo brings A's back.
    a.label_files.save()
    assert a.label_files.resolve("reload", None) == path
    assert np.array_equal(a.session.labels.labels, mine_b)
    a.painter.undo()
    assert np.array_equal(a.session.labels.labels, mine_a2)
    assert np.array_equal(_saved_labels(path), mine_b)


def test_autosave_reports_a_full_disk_once_and_resumes(
    tabs: tuple[ClientView, ClientView], monkeypatch: pytest.MonkeyPatch
) -> None:
    view = tabs[0]
    messages: list[tuple[str, str]] = []
    monkeypatch.setattr(view, "notify", lambda t, body, **_: messages.append((t, body)))
    real = session_module.save_labels
    full = True

    def disk_full_writer(path: Path, *args: object, **kwargs: object) -> Path:
        if full:
            raise FileWriteError(Path(path), OSError(errno.ENOSPC, "No space left on device"))
        return real(path, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(session_module, "save_labels", disk_full_writer)
    _paint(view, 0, 50)
    view.label_files.autosave_once()
    view.label_files.autosave_once()
    assert [t for t, _ in messages] == ["Autosave failed"]
    assert (
        "No space left on device" in messages[0][1]
        and view.session.autosave_path().name in messages[0][1]
    )
    full = False
    view.label_files.autosave_once()
    assert [t for t, _ in messages] == ["Autosave failed", "Autosave works again"]
    assert np.array_equal(_saved_labels(view.session.autosave_path()), view.session.labels.labels)
