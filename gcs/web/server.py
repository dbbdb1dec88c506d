"""An ASGI app served by uvicorn in a background thread: the daemon's API for tests, and the
live view of ``gcs demo --view``. Its own module so that the daemon and the live view both use it
and neither imports the other."""
from __future__ import annotations

import threading
import time


class DaemonThread:
    """The API served by uvicorn in a background thread (for tests and ``gcs demo``)."""

    def __init__(self, app, host: str = "127.0.0.1", port: int = 0):
        import socket

        import uvicorn

        if port == 0:
            s = socket.socket()
            s.bind((host, 0))
            port = s.getsockname()[1]
            s.close()
        self.url = f"http://{host}:{port}"
        self.server = uvicorn.Server(uvicorn.Config(app, host=host, port=port, log_level="warning"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def start(self) -> DaemonThread:
        self.thread.start()
        deadline = time.monotonic() + 10
        while not self.server.started and time.monotonic() < deadline:
            time.sleep(0.02)
        return self

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(5)
