"""A zenoh site on loopback for the deploy tests: certificates and rendered configurations."""

from __future__ import annotations

import socket
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
ZDIR = ROOT / "deploy" / "zenoh"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _render(template: str, out: Path, **subs: str) -> Path:
    text = (ZDIR / template).read_text()
    for k, v in subs.items():
        text = text.replace(f"@{k}@", v)
    out.write_text(text)
    return out


def wait(cond: Callable[[], bool], what: str, timeout: float = 30.0) -> None:
    """Poll ``cond`` until true (a busy machine may take long; a fixed sleep would flake)."""
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f"timed out waiting for: {what}"
        time.sleep(0.02)


@dataclass
class Tls:
    """A site's TLS material and rendered configurations, for one controller port."""

    root: Path
    port: int

    def controller_config(self) -> Path:
        return _render(
            "site-controller.json5",
            self.root / "controller.json5",
            TLS_DIR=str(self.root / "tls"),
            LISTEN=f"127.0.0.1:{self.port}",
        )

    def client_config(self, identity: str) -> Path:
        return _render(
            "site-client.json5",
            self.root / f"{identity}.json5",
            TLS_DIR=str(self.root / "tls"),
            CONNECT=f"127.0.0.1:{self.port}",
            IDENTITY=identity,
        )

    def client(self, identity: str) -> Any:
        import zenoh

        return zenoh.open(zenoh.Config.from_file(str(self.client_config(identity))))


def make_tls(tmp_path: Path) -> Tls:
    """A site's certificates from make-certs.sh in ``tmp_path/tls``, and a free port."""
    subprocess.run(
        ["sh", str(ZDIR / "make-certs.sh"), str(tmp_path / "tls")],
        check=True,
        capture_output=True,
        timeout=60,
    )
    return Tls(tmp_path, free_port())
