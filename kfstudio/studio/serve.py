"""Starting the studio server (``kfstudio studio`` and ``kfstudio demo``)."""

from __future__ import annotations

import socket
import time
from pathlib import Path

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data" / "forehand"


def port_is_free(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def start(videos, *, library=None, project=None, host: str = "127.0.0.1", port: int = 8080,
          workers: int = 1, level: str = "full"):
    """(server, studio) running in the background; viser moves to the next free port when
    ``port`` is busy, and the port taken is ``server.get_port()``."""
    import viser

    from .app import Studio

    for v in videos:
        if not Path(v).exists():
            raise FileNotFoundError(f"{v}: no such video")
    server = viser.ViserServer(host=host, port=port, verbose=False)
    server.gui.configure_theme(control_width="large", show_share_button=False)
    studio = Studio(server, videos, library=library, project=project, workers=workers,
                    level=level)
    server.on_client_connect(lambda client: studio.reset_camera(client))
    return server, studio


def serve_forever(videos, **kwargs) -> int:
    wanted = kwargs.get("port", 8080)
    host = kwargs.get("host", "127.0.0.1")
    busy = not port_is_free(host, wanted)
    server, studio = start(videos, **kwargs)
    port = server.get_port()
    if busy:
        print(f"port {wanted} is busy; the studio took port {port}")
    print(f"kfstudio studio: http://{host}:{port}  (ctrl+C to stop; work is autosaved to "
          f"{studio.session.project})", flush=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        studio.close()
        server.stop()
    return 0
