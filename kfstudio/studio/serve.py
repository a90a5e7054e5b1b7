"""Starting the studio server (``kfstudio studio`` and ``kfstudio demo``)."""

from __future__ import annotations

import os
import signal
import socket
import sys
import threading
import time
from pathlib import Path

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data" / "forehand"
PANEL_PX = 330  # the control panel's width


def port_is_free(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def start(videos, *, library=None, project=None, host: str = "127.0.0.1", port: int = 8080,
          workers: int = 1, level: str = "full", track=None, token: bool = True):
    """(server, studio) running in the background; viser moves to the next free port when
    ``port`` is busy, and the port taken is ``server.get_port()``. Only requests from the
    studio's own origin and host names, with the run's token (unless ``token`` is False),
    get through: ``studio.url`` is the address to open (see access.py)."""
    from ..track.pool import memory_workers, warm_pool
    from .access import Access, open_server
    from .app import Studio

    for v in videos:
        if not Path(v).exists():
            raise FileNotFoundError(f"{v}: no such video")
    access = Access.new(host, token=token)
    server = open_server(access, port)
    server.gui.configure_theme(control_width="medium", show_share_button=False)
    # docked at the right edge the panel takes its width from the canvas instead of covering
    # the frame; its minimize control folds it to a rail
    panel = server.gui.main_panel
    panel.dock_right()
    panel.set_width(PANEL_PX)
    studio = Studio(server, videos, library=library, project=project, workers=workers,
                    level=level, track=track)
    studio.url = access.url(server.get_port())
    server.on_client_connect(lambda client: _welcome(studio, client))
    # the matcher's worker processes start while the user marks key frames
    warm_pool(memory_workers(workers, studio.reader.size))
    return server, studio


def _welcome(studio, client) -> None:
    studio.reset_camera(client)
    first = [True]

    def fit_again(_camera) -> None:
        # the client's first camera report may carry its own start pose, sent before ours
        # arrived (seen in a loaded headless browser: the view stayed tilted); fit once
        # more then, now that its viewport's aspect is known too
        if first[0]:
            first[0] = False
            studio.reset_camera(client)

    client.camera.on_update(fit_again)
    for line in studio.session.recovery:  # what opening the project had to skip
        studio.notify("Project recovered", line, client, color="yellow")


def serve_forever(videos, **kwargs) -> int:
    wanted = kwargs.get("port", 8080)
    host = kwargs.get("host", "127.0.0.1")
    busy = not port_is_free(host, wanted)
    server, studio = start(videos, **kwargs)
    port = server.get_port()
    if busy:
        print(f"port {wanted} is busy; the studio took port {port}")
    for line in studio.session.recovery:
        print(f"kfstudio studio: project recovered: {line}", flush=True)
    print(f"kfstudio studio: {studio.url}  (ctrl+C to stop; work is autosaved to "
          f"{studio.session.project})", flush=True)
    if kwargs.get("token", True) is False:
        print("kfstudio studio: no access token (--no-token): any program on this machine "
              "can drive the studio", flush=True)
    def interrupt(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupt)  # a plain kill saves too, like ctrl+C
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        stop(server, studio)
    return 0


def stop(server, studio, limit: float = 2.0, leave: bool = True) -> None:
    """Save, then stop within ``limit`` seconds: the snapshot is written first; the server is
    stopped in the background; if anything still holds the process after that (a worker
    pool's exit handler), the process leaves anyway (``leave``), its work saved."""
    t0 = time.monotonic()
    try:
        studio.close()
    finally:
        stopper = threading.Thread(target=server.stop, daemon=True)
        stopper.start()
        stopper.join(timeout=max(0.1, limit - 0.5 - (time.monotonic() - t0)))
        print("kfstudio studio: stopped; work saved", flush=True)
        busy = [t for t in threading.enumerate()
                if t is not threading.current_thread() and not t.daemon and t.is_alive()]
        if busy and leave:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(0)
