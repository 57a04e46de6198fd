"""systemd ``sd_notify`` without a dependency: datagrams to ``$NOTIFY_SOCKET``.

With ``Type=notify`` and ``WatchdogSec=`` in the unit, the service sends ``READY=1`` once it
is ready, ``WATCHDOG=1`` from the control loop itself while the loop is healthy (so a hung
or failing loop gets restarted), and ``STOPPING=1`` on shutdown. A leading ``@`` in the
socket path means the Linux abstract namespace. Without ``$NOTIFY_SOCKET`` every call is a
no-op. Sending never blocks and never raises; failures are counted and logged once.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping

__all__ = ["SdNotifier"]

_LOG = logging.getLogger("firmware_py.service.sdnotify")


class SdNotifier:
    """Client of the systemd notification socket.

    Parameters
    ----------
    environ:
        Where ``NOTIFY_SOCKET``, ``WATCHDOG_USEC`` and ``WATCHDOG_PID`` are read;
        :data:`os.environ` by default.
    enabled:
        False disables every message.

    Attributes
    ----------
    watchdog_interval_ns:
        Minimum time between two ``WATCHDOG=1``: a quarter of ``WATCHDOG_USEC``; ``None``
        when systemd asked for no watchdog (or for another process's).
    sent, errors:
        Datagrams sent and failed sends.
    """

    def __init__(self, environ: Mapping[str, str] | None = None, *, enabled: bool = True) -> None:
        env = os.environ if environ is None else environ
        path = env.get("NOTIFY_SOCKET") if enabled else None
        self.address: str | None = None
        if path:
            self.address = "\0" + path[1:] if path.startswith("@") else path
        self.watchdog_interval_ns: int | None = None
        usec = env.get("WATCHDOG_USEC")
        pid = env.get("WATCHDOG_PID")
        if self.address and usec and (not pid or pid == str(os.getpid())):
            try:
                value = int(usec)
            except ValueError:
                value = 0
            if value > 0:
                self.watchdog_interval_ns = value * 1000 // 4
        self._sock: socket.socket | None = None
        self._last_watchdog_ns: int | None = None
        self._logged = False
        self.sent = 0
        self.errors = 0

    @property
    def enabled(self) -> bool:
        """True when a notification socket is configured."""
        return self.address is not None

    def notify(self, *assignments: str) -> bool:
        """Send ``KEY=VALUE`` lines as one datagram; True when it was sent."""
        if self.address is None:
            return False
        data = "\n".join(assignments).encode()
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)
            self._sock.sendto(data, self.address)
        except OSError as exc:
            self.errors += 1
            if not self._logged:
                self._logged = True
                _LOG.warning(
                    "sd_notify to %r failed: %s (further failures not logged)", self.address, exc
                )
            return False
        self.sent += 1
        return True

    def ready(self, status: str | None = None) -> bool:
        """``READY=1`` (and ``STATUS=``)."""
        return self.notify("READY=1", *(() if status is None else (f"STATUS={status}",)))

    def stopping(self) -> bool:
        """``STOPPING=1``."""
        return self.notify("STOPPING=1")

    def status(self, text: str) -> bool:
        """``STATUS=text`` (shown by ``systemctl status``)."""
        return self.notify(f"STATUS={text}")

    def watchdog(self, now_ns: int) -> bool:
        """``WATCHDOG=1``, at most once per :attr:`watchdog_interval_ns`; True when sent."""
        interval = self.watchdog_interval_ns
        if interval is None:
            return False
        last = self._last_watchdog_ns
        if last is not None and now_ns - last < interval:
            return False
        self._last_watchdog_ns = now_ns
        return self.notify("WATCHDOG=1")

    def close(self) -> None:
        """Close the socket (a later message opens it again)."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None
