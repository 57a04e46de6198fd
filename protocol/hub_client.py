"""The client side of the embedded hub: python-can's ``socketcand`` bus with working filters.

python-can's socketcand client applies ``can_filters`` in :meth:`can.BusABC.recv`, after each
frame has crossed TCP, been parsed and been turned into a :class:`can.Message`; and a
``recv(timeout=0)`` that meets a non-matching frame returns ``None`` although matching frames
may wait behind it, which would end a control loop's drain early. :class:`HubClientBus`
fixes both:

* it sends the filters to the hub (``< rawfilter … >``, see :mod:`protocol.hub`), which then
  never relays other frames: a flood of unknown IDs costs the client's process nothing;
* it filters again itself (a real socketcand daemon does not know the command and replies
  with an error line, which python-can logs once as an invalid frame), skipping non-matching
  frames inside one receive call so that ``recv(timeout=0)`` returns ``None`` only when
  nothing matching is waiting.

Examples
--------
>>> from protocol.hub import SocketcandHub
>>> with SocketcandHub() as hub:
...     bus = HubClientBus("pss0", "127.0.0.1", hub.port,
...                        can_filters=[{"can_id": 0x101, "can_mask": 0x7FF}])
...     bus.filters_sent
...     bus.shutdown()
1
"""

from __future__ import annotations

from typing import Any

import can
from can.interfaces.socketcand import SocketCanDaemonBus

__all__ = ["HubClientBus", "rawfilter_line"]


def rawfilter_line(filters: can.typechecking.CanFilters | None) -> str:
    """The hub command that sets ``filters`` (python-can's form); no filters: receive all."""
    parts = []
    for f in filters or ():
        ext = f.get("extended")
        kind = "a" if ext is None else ("e" if ext else "s")
        parts.append(f"{int(f['can_id']):X} {int(f['can_mask']):X} {kind}")
    return f"< rawfilter {len(parts)}{''.join(' ' + p for p in parts)} >"


class HubClientBus(SocketCanDaemonBus):
    """A socketcand client whose receive filters are applied by the hub and never cut a
    non-blocking drain short (see the module docstring).

    Parameters
    ----------
    channel, host, port, tcp_tune:
        As python-can's ``socketcand`` interface.
    can_filters:
        python-can receive filters; sent to the hub and applied here too.
    """

    def __init__(
        self,
        channel: str,
        host: str,
        port: int,
        tcp_tune: bool = False,
        can_filters: can.typechecking.CanFilters | None = None,
        **kwargs: Any,
    ) -> None:
        self.filters_sent = 0
        """Filters last sent to the hub."""
        self.filtered_here = 0
        """Frames that reached this process and matched no filter (the hub did not filter)."""
        super().__init__(  # type: ignore[no-untyped-call]  # python-can leaves it untyped
            channel, host, port, tcp_tune=tcp_tune, can_filters=can_filters, **kwargs
        )

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        # Called by BusABC.__init__ (after the handshake) and by set_filters.
        self._tcp_send(rawfilter_line(filters))
        self.filters_sent = len(filters or ())

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        recv = super()._recv_internal
        msg, _ = recv(timeout)  # type: ignore[no-untyped-call]
        while msg is not None and not self._matches_filters(msg):
            self.filtered_here += 1
            msg, _ = recv(0.0)  # type: ignore[no-untyped-call]
        return msg, True
