"""Projects under several clients, kills and damage: the journal is the order edits happened
in, a stale edit is refused (never journaled), a damaged line costs only itself, and the
studio and CLI report failures where the user is."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from kfstudio.studio.session import UNDO_LIMIT, EditRefused, ProjectFormatError, Session

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_data" / "forehand"
VIDEO = SAMPLE / "video.mp4"


def kill(s: Session) -> None:
    """As if the process died now: the journal is on disk, no snapshot is written."""
    s._journal.close()


def reopen(s: Session) -> Session:
    return Session(VIDEO, s.project)


def test_a_drag_on_a_key_frame_another_client_deleted_is_refused_and_not_journaled(tmp_path):
    s = Session(VIDEO, tmp_path / "p")
    s.edit("add_keyframe", frame=5, name="k", half="upper")
    s.snapshot()
    s.drag("set_joint", client="A", name="k", joint=2, x=10.0, y=10.0)
    assert s.spec("k")["joints"][2][:2] == [10.0, 10.0]  # A's preview is visible
    s.edit("remove_keyframe", name="k")  # client B
    with pytest.raises(EditRefused, match="no key frame named 'k'"):
        s.end_drag("set_joint", client="A", name="k", joint=2, x=12.0, y=12.0)
    journal = (s.project / "journal.jsonl").read_text().splitlines()
    assert [json.loads(line)["op"] for line in journal] == ["remove_keyframe"]
    live = s.state
    kill(s)
    again = reopen(s)
    assert again.state == live and again.recovery == []
    again.close()


def test_a_drag_commits_on_top_of_edits_other_clients_made_meanwhile(tmp_path):
    s = Session(VIDEO, tmp_path / "p")
    s.edit("add_keyframe", frame=5, name="k", half="upper")
    for x in range(5):
        s.drag("set_joint", client="A", name="k", joint=3, x=float(x), y=1.0)
        if x == 2:
            s.edit("correct_joint", frame=40, joint=6, x=7.0, y=8.0)  # client B
            s.edit("add_keyframe", frame=60, name="b", half="lower")
    s.end_drag("set_joint", client="A", name="k", joint=3, x=42.0, y=1.0)
    assert s.spec("k")["joints"][3][0] == 42.0
    assert s.corrections() == {40: {6: [7.0, 8.0, 1.0]}} and s.spec("b")
    live = s.state
    kill(s)
    again = reopen(s)
    assert again.state == live
    again.undo()  # the drag is the last step: undoing it keeps B's edits
    assert again.spec("k")["joints"][3] == [0.0, 0.0, 0.0] and again.spec("b")
    again.close()


def _random_client(s: Session, stop: threading.Event, seed: str, cid: int) -> None:
    rng = random.Random(seed)
    while not stop.is_set():
        names = [k["name"] for k in s.state["keyframes"]] or ["k0"]
        op = rng.choice(["joint", "drag", "remove", "add", "correct", "undo", "redo"])
        try:
            if op == "joint":
                s.edit("set_joint", name=rng.choice(names), joint=rng.randrange(14),
                       x=rng.uniform(0, 400), y=rng.uniform(0, 300))
            elif op == "drag":
                name = rng.choice(names)
                for _ in range(3):
                    s.drag("set_joint", client=cid, name=name, joint=2, x=rng.uniform(0, 9),
                           y=1.0)
                s.end_drag("set_joint", client=cid, name=name, joint=2, x=5.0, y=5.0)
            elif op == "remove":
                s.edit("remove_keyframe", name=rng.choice(names))
            elif op == "add":
                s.edit("add_keyframe", frame=rng.randrange(100), name=f"k{cid}", half="upper")
            elif op == "correct":
                s.edit("correct_joint", frame=rng.randrange(100), joint=6, x=1.0, y=2.0)
            else:
                getattr(s, op)()
        except EditRefused:
            pass


def test_four_clients_editing_then_a_kill_reopen_as_the_live_state(tmp_path):
    for trial in range(3):
        s = Session(VIDEO, tmp_path / f"p{trial}")
        s.edit("add_keyframe", frame=1, name="k0", half="upper")
        stop = threading.Event()
        threads = [threading.Thread(target=_random_client, args=(s, stop, f"{trial}-{c}", c))
                   for c in range(4)]
        for t in threads:
            t.start()
        time.sleep(0.6)
        stop.set()
        for t in threads:
            t.join()
        live, seq = s.state, s.seq
        kill(s)
        again = reopen(s)
        assert seq > 20 and again.seq == seq and again.state == live, trial
        assert again.recovery == []
        again.close()


CHILD = """
import random, sys, threading
from kfstudio.studio.session import EditRefused, Session
s = Session(sys.argv[1], sys.argv[2])
s.edit("add_keyframe", frame=1, name="k0", half="upper")
lock = threading.Lock()
def client(cid):
    rng = random.Random(cid)
    while True:
        try:
            if rng.random() < 0.5:
                s.edit("set_joint", name="k0", joint=rng.randrange(14), x=rng.uniform(0, 99),
                       y=1.0)
            else:
                s.edit("correct_joint", frame=rng.randrange(50), joint=3, x=1.0, y=2.0)
        except EditRefused:
            continue
        with lock:
            print(s.seq, flush=True)
for c in range(4):
    threading.Thread(target=client, args=(c,), daemon=True).start()
threading.Event().wait()
"""


@pytest.mark.slow
def test_kill_9_during_edits_loses_no_acknowledged_edit(tmp_path):
    for trial in range(2):
        project = tmp_path / f"p{trial}"
        with subprocess.Popen([sys.executable, "-c", CHILD, str(VIDEO), str(project)],
                              stdout=subprocess.PIPE, text=True, cwd=tmp_path) as proc:
            seen = []
            deadline = time.monotonic() + 60
            while len(seen) < 200 + 150 * trial and time.monotonic() < deadline:
                seen.append(int(proc.stdout.readline()))
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
        again = Session(VIDEO, project)
        assert seen and again.seq >= max(seen)  # every acknowledged edit is there
        # at most the edit in flight is lost, as a line cut short
        assert all("cut short" in r or "kept as" in r for r in again.recovery), again.recovery
        again.close()


def test_damaged_journal_lines_cost_only_themselves(tmp_path):
    s = Session(VIDEO, tmp_path / "p")
    s.edit("add_keyframe", frame=5, name="k", half="upper")
    s.snapshot()
    s.edit("set_joint", name="k", joint=1, x=3.0, y=4.0)
    kill(s)
    with open(s.project / "journal.jsonl", "ab") as fh:
        fh.write(b'{"op": "set_joint", "args": {}}\n')                       # no seq
        fh.write(b'{"seq": 10, "op": "explode", "args": {}}\n')               # unknown op
        fh.write(b'{"seq": 11, "op": "set_joint", "args": {"name": "k"}}\n')  # wrong args
        fh.write(b'\xff\xfe{"seq": 12}\n')                                    # not UTF-8
        fh.write(b'{"seq": 13, "op": "import_keyframes", "args": {"file": '
                 b'"../../../../etc/passwd", "names": ["x"]}}\n')             # outside
        fh.write(b'{"seq": 14, "op": "correct_joint", "args": {"frame": 9, "joint": 0, '
                 b'"x": 1.0, "y": 2.0}}\n')                                   # fine
        fh.write(b'{"seq": 15, "op": "set_jo')                                 # cut short
    again = reopen(s)
    assert again.spec("k")["joints"][1] == [3.0, 4.0, 1.0]
    assert again.corrections() == {9: {0: [1.0, 2.0, 1.0]}}
    text = "\n".join(again.recovery)
    for line, why in [(2, "seq"), (3, "unknown edit"), (4, "set_joint"), (5, "UTF-8"),
                      (6, "plain .kfl name"), (8, "cut short")]:
        assert f"journal line {line}: skipped" in text and why in text, (line, text)
    kept = list(s.project.glob("journal.jsonl.rejected-*"))
    assert len(kept) == 1 and b"etc/passwd" in kept[0].read_bytes()
    again.close()
    third = reopen(s)  # the recovered state was saved: nothing more to report
    assert third.recovery == [] and third.corrections() == {9: {0: [1.0, 2.0, 1.0]}}
    third.close()


def test_a_snapshot_naming_a_file_outside_the_project_is_refused(tmp_path):
    s = Session(VIDEO, tmp_path / "p")
    s.edit("add_keyframe", frame=5, name="k", half="upper")
    s.close()
    doc = json.loads((s.project / "project.json").read_text())
    doc["state"]["keyframes"][0]["imported"] = {"file": "../../secret.kfl", "name": "k"}
    (s.project / "project.json").write_text(json.dumps(doc))
    # refused as a snapshot: the project opens from the previous one and its journal, with
    # the refused file kept aside and the reason said
    again = reopen(s)
    assert any("plain .kfl name" in line and "previous snapshot" in line
               for line in again.recovery)
    assert [k["name"] for k in again.state["keyframes"]] == ["k"]
    assert again.state["keyframes"][0].get("imported") is None
    again.close()
    (s.project / "project.prev.json").unlink()
    (s.project / "project.json").write_text(json.dumps(doc))
    with pytest.raises(ProjectFormatError, match=r"plain \.kfl name"):
        reopen(s)  # with nothing to fall back on: refused


def test_undo_history_reopens_as_it_was_live(tmp_path):
    s = Session(VIDEO, tmp_path / "p")
    s.edit("add_keyframe", frame=5, name="k", half="upper")
    for i in range(UNDO_LIMIT + 20):
        s.edit("set_joint", name="k", joint=0, x=float(i), y=0.0)
    assert len(s.undo_stack) == UNDO_LIMIT
    s.snapshot()
    for _ in range(UNDO_LIMIT + 10):
        s.undo()
    live = s.state
    kill(s)
    again = reopen(s)
    assert again.state == live
    again.close()


def test_temp_files_of_killed_writes_are_removed_on_open(tmp_path):
    s = Session(VIDEO, tmp_path / "p")
    s.close()
    old = [s.project / ".project.json.abc123.json", s.project / ".journal.jsonl.x1.jsonl",
           s.project / "imported" / ".abc.kfl.q9.kfl"]
    fresh = s.project / ".project.json.new999.json"
    for p in old + [fresh]:
        p.write_bytes(b"partial")
    for p in old:
        os.utime(p, (time.time() - 3600, time.time() - 3600))
    reopen(s).close()
    assert not any(p.exists() for p in old) and fresh.exists()  # a live write is left alone


def test_a_rejected_upload_leaves_nothing_behind(tmp_path):
    from kfstudio.io.library import LibraryFormatError
    from tests.fuzzing import FIXTURE, write_bomb

    s = Session(VIDEO, tmp_path / "p")
    good = FIXTURE.read_bytes()
    corrupt = bytearray(good)
    corrupt[200:260] = bytes(60)
    write_bomb(tmp_path / "bomb.kfl", {}, "manifest.json", 1 << 30)
    for data in (bytes(corrupt), (tmp_path / "bomb.kfl").read_bytes(), b"not a zip"):
        with pytest.raises(LibraryFormatError, match="the uploaded file"):
            s.import_library(data)
        assert list((s.project / "imported").iterdir()) == []
    assert s.import_library(good) and len(list((s.project / "imported").iterdir())) == 1
    s.close()


def test_cli_reports_an_unexpected_error_in_one_line_and_a_log(tmp_path, monkeypatch, capsys):
    from kfstudio import cli

    monkeypatch.setenv("KFSTUDIO_CACHE", str(tmp_path / "cache"))

    def broken(args):
        raise RuntimeError("something inside broke")

    monkeypatch.setattr(cli, "_cmd_synth", broken)
    assert cli.main(["synth", "--out", str(tmp_path / "x")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unexpected error: RuntimeError: something inside broke" in err[0]
    log = Path(err[0].rsplit("details are in ", 1)[1])
    assert log.is_relative_to(tmp_path / "cache") and "Traceback" in log.read_text()
    for argv in (["synth", "--out", "x", "--seconds", "-1"], ["synth", "--out", "x",
                 "--seconds", "nan"], ["track", "v.mp4", "--library", "l", "--out", "o",
                                       "--workers", "0"]):
        with pytest.raises(SystemExit) as exit_:
            cli.main(argv)
        assert exit_.value.code == 2


def test_cli_refuses_a_library_bomb_quickly(tmp_path):
    from tests.fuzzing import FIXTURE, write_bomb

    write_bomb(tmp_path / "bomb.kfl", {}, "manifest.json", 2 << 30)
    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "kfstudio.cli", "library", "info",
                          str(tmp_path / "bomb.kfl")], capture_output=True, text=True,
                         cwd=tmp_path)
    assert out.returncode == 2 and "manifest.json declares" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and time.perf_counter() - t < 10
    assert FIXTURE.exists()


@pytest.fixture()
def two_video_studio(tmp_path):
    pytest.importorskip("viser")
    from kfstudio.io import open_video, write_video
    from kfstudio.studio.serve import start

    short = tmp_path / "short.mp4"
    with open_video(VIDEO) as v:
        write_video(short, (v[i] for i in range(30)), v.fps, v.size)
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video at all")
    server, st = start([str(short), str(bad)], project=tmp_path / "projects", port=0,
                       workers=2)
    yield st, short, bad
    st.close()
    if st.job is not None:
        st.job.join(timeout=30)  # a cancelled run winds down before the server goes
    server.stop()


def test_a_bad_video_in_the_selector_leaves_the_open_one_working(two_video_studio):
    from kfstudio.io.video import VideoError

    st, short, bad = two_video_studio
    with pytest.raises(VideoError):
        st.open_video(str(bad))
    assert st.session.video == str(short)
    st.session.edit("add_keyframe", frame=3, name="k", half="upper")  # still writable
    assert st.reader[3].shape[2] == 3


def test_stopping_during_a_matcher_run_saves_and_returns_within_2_s(tmp_path):
    pytest.importorskip("viser")
    from kfstudio.io import open_video, write_video
    from kfstudio.io.library import read_library
    from kfstudio.studio.serve import start

    longer = tmp_path / "longer.mp4"  # a run long enough to be stopped halfway
    with open_video(VIDEO) as v:
        write_video(longer, (v[i] for i in range(300)), v.fps, v.size)
    server, st = start([str(longer)], project=tmp_path / "projects", port=0, workers=2)
    try:
        st.session.import_library((SAMPLE / "library.kfl").read_bytes())
        st.run_matcher()
        time.sleep(3.0)  # the worker processes are started and busy
        assert st.job.is_alive()
        t = time.perf_counter()
        st.close()
        took = time.perf_counter() - t
    finally:
        if st.job is not None:
            st.job.join(timeout=30)
        server.stop()
    assert took < 2.0
    assert (st.session.project / "project.json").exists()
    assert read_library(SAMPLE / "library.kfl")


@pytest.mark.parametrize("damage", [b"", b'{"format": "kfstudio-pro', b"\xff\xfe{}", b"[1, 2]",
                                    None])
def test_a_damaged_snapshot_opens_from_the_previous_one_and_the_journals(tmp_path, damage):
    s = Session(VIDEO, tmp_path / "p")
    s.edit("add_keyframe", frame=1, name="a", half="upper")
    s.snapshot()  # generation 1
    s.edit("set_joint", name="a", joint=2, x=5.0, y=6.0)
    s.edit("add_keyframe", frame=4, name="b", half="lower")
    s.snapshot()  # generation 2: this one gets damaged
    s.edit("correct_joint", frame=9, joint=3, x=1.0, y=2.0)
    live = s.state
    kill(s)
    snap = tmp_path / "p" / "project.json"
    if damage is None:
        snap.unlink()  # stopped between moving the old snapshot aside and writing the new
    else:
        snap.write_bytes(damage)
    again = reopen(s)
    assert again.state == live
    if damage is not None:
        assert any("previous snapshot" in line for line in again.recovery)
        assert list((tmp_path / "p").glob("project.json.damaged-*"))
    again.close()


def test_a_snapshot_from_a_newer_kfstudio_is_refused_not_replaced(tmp_path):
    s = Session(VIDEO, tmp_path / "p")
    s.edit("add_keyframe", frame=1, name="a", half="upper")
    s.snapshot()
    s.snapshot()
    s.close()
    snap = tmp_path / "p" / "project.json"
    doc = json.loads(snap.read_text())
    doc["format_version"] = 99
    snap.write_text(json.dumps(doc))
    with pytest.raises(ProjectFormatError, match="newer kfstudio"):
        Session(VIDEO, tmp_path / "p")
    assert json.loads(snap.read_text())["format_version"] == 99


def test_a_field_nested_600_deep_is_refused_not_opened_into_recursion(tmp_path):
    s = Session(VIDEO, tmp_path / "p")
    s.edit("add_keyframe", frame=5, name="k", half="upper")
    s.close()
    snap = tmp_path / "p" / "project.json"
    doc = json.loads(snap.read_text())
    deep = []
    for _ in range(600):
        deep = [deep]
    doc["state"]["keyframes"][0]["note"] = deep
    snap.write_text(json.dumps(doc))
    (tmp_path / "p" / "project.prev.json").unlink()
    with pytest.raises(ProjectFormatError, match="nested more than"):
        reopen(s)
    line = json.dumps({"seq": 99, "op": "set_joint", "args": {"name": "k", "x": deep}})
    (tmp_path / "p" / "project.json").write_text(json.dumps(
        {**doc, "state": {**doc["state"], "keyframes": []}}))
    (tmp_path / "p" / "journal.jsonl").write_text(line + "\n")
    again = reopen(s)
    assert any("nested more than" in r for r in again.recovery)
    again.edit("add_keyframe", frame=2, name="j", half="upper")  # edits work
    again.close()


def test_a_project_with_its_own_skeleton_reopens_without_the_library(tmp_path):
    from kfstudio.model import Skeleton

    racket = Skeleton(("grip", "head", "butt"), ((0, 1), (0, 2)), (-1, 0, 0), (0, 1, 2), (),
                      (0, 1, 2))
    s = Session(VIDEO, tmp_path / "p", skeleton=racket)
    s.edit("add_keyframe", frame=3, name="k", half="upper",
           joints=[[1.0, 2.0, 1.0]] * 3)
    s.close()
    again = Session(VIDEO, tmp_path / "p")  # no library given
    assert again.skeleton.joints == ("grip", "head", "butt") and again.recovery == []
    again.close()


def test_a_missing_imported_library_is_said_when_the_project_opens(tmp_path):
    s = Session(VIDEO, tmp_path / "p")
    s.import_library((SAMPLE / "library.kfl").read_bytes())
    s.close()
    for f in (tmp_path / "p" / "imported").iterdir():
        f.unlink()
    again = Session(VIDEO, tmp_path / "p")
    assert any("missing from the project" in line for line in again.recovery)
    again.close()
