"""Build any python-can bus from a typed, validated configuration.

:class:`BusConfig` is the ``bus:`` section of the YAML configuration; :func:`open_bus` turns
it into a :class:`can.BusABC`, ignoring python-can's own configuration files and environment
so that the YAML alone decides. :func:`unit_filters` gives the exact-match receive filters for
one generator unit's frames, read from ``pss.dbc``.

Examples
--------
>>> from protocol.frames import FrameKind
>>> cfg = BusConfig.from_mapping({"interface": "virtual", "channel": "doc"})
>>> with open_bus(cfg, filters=unit_filters(1, [FrameKind.PSS_INPUT])) as bus:
...     bus.channel_info
'Virtual bus channel doc'
"""

from __future__ import annotations

import keyword
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, fields
from typing import Any

import can

from protocol.codec import default_codec
from protocol.dbc import PssDatabase
from protocol.errors import BusError, ConfigError
from protocol.frames import FrameKind

__all__ = [
    "FORBIDDEN_INTERFACES",
    "BusConfig",
    "CanFilter",
    "OptionValue",
    "open_bus",
    "unit_filters",
]

STANDARD_ID_MASK = 0x7FF
EXTENDED_ID_MASK = 0x1FFF_FFFF
MAX_BITRATE = 10_000_000

FORBIDDEN_INTERFACES = frozenset({"udp_multicast"})
"""Refused: python-can's ``udp_multicast`` datagrams leave the host on the default interface."""

OptionValue = str | int | float | bool
_RESERVED_OPTIONS = frozenset(
    {
        "interface",
        "channel",
        "bitrate",
        "receive_own_messages",
        "can_filters",
        "ignore_config",
        "config_context",
    }
)


def _check_int(name: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(name, f"must be an integer, got {value!r}")
    if not lo <= value <= hi:
        raise ConfigError(name, f"must be in {lo}..{hi}, got {value}")
    return value


@dataclass(frozen=True, slots=True)
class CanFilter:
    """One receive filter: a frame passes when ``id & can_mask == can_id & can_mask``.

    Parameters
    ----------
    can_id:
        Identifier to match, 11-bit (or 29-bit when ``extended``).
    can_mask:
        Bits of the identifier that must match; 0x7FF is an exact standard-ID match.
    extended:
        Match extended (29-bit) frames instead of standard ones.
    """

    can_id: int
    can_mask: int = STANDARD_ID_MASK
    extended: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.extended, bool):
            raise ConfigError("extended", f"must be true or false, got {self.extended!r}")
        limit = EXTENDED_ID_MASK if self.extended else STANDARD_ID_MASK
        _check_int("can_id", self.can_id, 0, limit)
        _check_int("can_mask", self.can_mask, 0, limit)

    def to_python_can(self) -> can.typechecking.CanFilter:
        """The filter as python-can's ``can_filters`` entry."""
        return {"can_id": self.can_id, "can_mask": self.can_mask, "extended": self.extended}


@dataclass(frozen=True, slots=True)
class BusConfig:
    """Which python-can interface to open, and how.

    Parameters
    ----------
    interface:
        python-can interface name (``"socketcan"``, ``"virtual"``, ``"slcan"``, a plugin…).
        ``udp_multicast`` is refused (see :data:`FORBIDDEN_INTERFACES`).
    channel:
        Interface channel: ``"can0"``, ``"vcan0"``, a virtual bus name, a serial URL.
    bitrate:
        Nominal bit rate in bit/s, where the interface sets it (SocketCAN takes it from
        ``ip link`` instead); ``None`` leaves the interface default.
    receive_own_messages:
        Deliver this bus's own transmissions back to it.
    filters:
        Receive filters applied by the interface (in the kernel for SocketCAN); empty
        receives everything.
    options:
        Further interface-specific constructor arguments as (name, scalar) pairs, e.g.
        ``(("local_loopback", True),)`` for SocketCAN or ``(("tty_baudrate", 115200),)``
        for slcan. Names must not repeat the fields above.
    """

    interface: str
    channel: str | int | None = None
    bitrate: int | None = None
    receive_own_messages: bool = False
    filters: tuple[CanFilter, ...] = ()
    options: tuple[tuple[str, OptionValue], ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.interface, str) or not self.interface:
            raise ConfigError(
                "interface", f"must be a python-can interface name, got {self.interface!r}"
            )
        if self.interface in FORBIDDEN_INTERFACES:
            raise ConfigError(
                "interface",
                "udp_multicast sends datagrams off the host; use virtual, socketcan or the "
                "embedded TCP transport",
            )
        if self.interface not in can.interfaces.VALID_INTERFACES:
            raise ConfigError(
                "interface",
                f"unknown interface {self.interface!r}; python-can knows "
                f"{sorted(can.interfaces.VALID_INTERFACES)}",
            )
        if self.channel is not None and (
            isinstance(self.channel, bool) or not isinstance(self.channel, str | int)
        ):
            raise ConfigError("channel", f"must be a string or an integer, got {self.channel!r}")
        if self.bitrate is not None:
            _check_int("bitrate", self.bitrate, 1, MAX_BITRATE)
        if not isinstance(self.receive_own_messages, bool):
            raise ConfigError("receive_own_messages", "must be true or false")
        for i, flt in enumerate(self.filters):
            if not isinstance(flt, CanFilter):
                raise ConfigError(f"filters[{i}]", f"must be a CanFilter, got {flt!r}")
        for name, value in self.options:
            if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name):
                raise ConfigError("options", f"option name {name!r} is not an identifier")
            if name in _RESERVED_OPTIONS:
                raise ConfigError(f"options.{name}", "set this with its own field, not an option")
            if not isinstance(value, str | int | float | bool):
                raise ConfigError(f"options.{name}", f"must be a scalar, got {value!r}")

    @classmethod
    def from_mapping(cls, data: Mapping[str, object], *, prefix: str = "bus") -> BusConfig:
        """Build from a YAML mapping; every error names ``<prefix>.<field>``.

        Parameters
        ----------
        data:
            Keys: ``interface`` (required), ``channel``, ``bitrate``,
            ``receive_own_messages``, ``filters`` (list of mappings with ``can_id``,
            ``can_mask``, ``extended``), ``options`` (mapping of scalars).
        prefix:
            Dotted path of ``data`` in the configuration file.

        Raises
        ------
        ConfigError
            On a missing, unknown, mistyped or out-of-range field.
        """
        if not isinstance(data, Mapping):
            raise ConfigError(prefix, f"must be a mapping, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        for key in data:
            if key not in known:
                raise ConfigError(
                    f"{prefix}.{key}", f"unknown field; expected one of {sorted(known)}"
                )
        if "interface" not in data:
            raise ConfigError(f"{prefix}.interface", "is required")
        filters = tuple(
            _filter_from_mapping(item, f"{prefix}.filters[{i}]")
            for i, item in enumerate(_sequence(data.get("filters", ()), f"{prefix}.filters"))
        )
        options = data.get("options", {})
        if not isinstance(options, Mapping):
            raise ConfigError(f"{prefix}.options", "must be a mapping of name: value")
        try:
            return cls(
                interface=data["interface"],  # type: ignore[arg-type]
                channel=data.get("channel"),  # type: ignore[arg-type]
                bitrate=data.get("bitrate"),  # type: ignore[arg-type]
                receive_own_messages=data.get("receive_own_messages", False),  # type: ignore[arg-type]
                filters=filters,
                options=tuple((str(k), v) for k, v in options.items()),
            )
        except ConfigError as exc:
            raise ConfigError(f"{prefix}.{exc.field}", exc.message) from None


def _sequence(value: object, name: str) -> list[object]:
    if isinstance(value, str | bytes) or not isinstance(value, Iterable):
        raise ConfigError(name, "must be a list")
    return list(value)


def _filter_from_mapping(item: object, name: str) -> CanFilter:
    if not isinstance(item, Mapping):
        raise ConfigError(name, "must be a mapping with can_id, can_mask, extended")
    unknown = set(item) - {"can_id", "can_mask", "extended"}
    if unknown:
        raise ConfigError(f"{name}.{sorted(unknown)[0]}", "unknown field")
    if "can_id" not in item:
        raise ConfigError(f"{name}.can_id", "is required")
    try:
        return CanFilter(
            can_id=item["can_id"],
            can_mask=item.get("can_mask", STANDARD_ID_MASK),
            extended=item.get("extended", False),
        )
    except ConfigError as exc:
        raise ConfigError(f"{name}.{exc.field}", exc.message) from None


def open_bus(config: BusConfig, *, filters: Iterable[CanFilter] = ()) -> can.BusABC:
    """Open the bus described by ``config``.

    Parameters
    ----------
    config:
        Interface, channel and options.
    filters:
        Receive filters added to ``config.filters``, typically :func:`unit_filters`. SocketCAN
        applies them in the kernel and the embedded hub before a frame leaves it
        (``socketcand`` opens a :class:`protocol.hub_client.HubClientBus`); other interfaces
        filter in python-can's ``recv``.

    Returns
    -------
    can.BusABC
        The open bus; the caller shuts it down (``with`` or ``shutdown()``).

    Raises
    ------
    BusError
        If python-can cannot open it (missing driver, no such channel, bad option).
    """
    all_filters = [f.to_python_can() for f in (*config.filters, *filters)]
    kwargs: dict[str, Any] = dict(config.options)
    if config.interface == "socketcand":
        # python-can's socketcand client leaves Nagle's algorithm on unless tcp_tune is set:
        # a 200 Hz stream of small frames then waits for the peer's delayed ACK, up to 40 ms
        # (a HIL controller was handed a 45 ms old sample; BENCHMARKS.md)
        kwargs.setdefault("tcp_tune", True)
    if config.bitrate is not None:
        kwargs["bitrate"] = config.bitrate
    try:
        if config.interface == "socketcand":
            # python-can's client with filters that the hub applies (protocol.hub_client)
            from protocol.hub_client import HubClientBus

            return HubClientBus(
                channel=str(config.channel),
                receive_own_messages=config.receive_own_messages,
                can_filters=all_filters or None,
                **kwargs,
            )
        return can.Bus(
            channel=config.channel,
            interface=config.interface,
            ignore_config=True,
            receive_own_messages=config.receive_own_messages,
            can_filters=all_filters or None,
            **kwargs,
        )
    except Exception as exc:  # backends raise CanError, OSError, ValueError, TypeError, ...
        raise BusError(
            f"cannot open bus interface={config.interface!r} channel={config.channel!r}: "
            f"{type(exc).__name__}: {exc}"
        ) from exc


def unit_filters(
    unit: int, kinds: Iterable[FrameKind], *, database: PssDatabase | None = None
) -> tuple[CanFilter, ...]:
    """Exact-match receive filters for the given frames of one generator unit.

    Parameters
    ----------
    unit:
        Generator unit, 1..15.
    kinds:
        Frames this node receives, e.g. ``[FrameKind.PSS_INPUT]`` for the controller.
    database:
        Contract to read the IDs from; the packaged ``pss.dbc`` by default.

    Raises
    ------
    UnknownFrameError
        If the database lacks a frame for ``unit``.
    """
    if database is None:
        database = default_codec().database
    return tuple(
        CanFilter(
            can_id=spec.frame_id,
            can_mask=EXTENDED_ID_MASK if spec.is_extended_id else STANDARD_ID_MASK,
            extended=spec.is_extended_id,
        )
        for spec in (database.spec(kind, unit) for kind in kinds)
    )
