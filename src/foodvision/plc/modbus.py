"""Modbus TCP transport of line actions (``pymodbus``): client and the simulator's server.

Register layout (holding registers, device id ``unit``; every 32-bit value is
two registers, high word first).  Addresses are those of :class:`ModbusLayout`
(defaults below) and can be moved to match a PLC program:

=========  =====  ======  =====================================================
register   words  access  meaning
=========  =====  ======  =====================================================
0          1      read    encoder count
2          1      read    epoch (increments at every PLC restart)
4          2      write   simulation only: drive the encoder (count, ticks/s)
16         8      write   command mailbox: one action frame (16 registers,
                          written in one "write multiple registers", FC 16)
48         5      read    acknowledgement of the last frame: id high, id low,
                          status (1 armed, 2 duplicate, 3 late, 4 invalid),
                          encoder count at arrival, epoch
=========  =====  ======  =====================================================

An action frame is :func:`foodvision.plc.actions.encode`: id (2 words), kind,
five arguments.  The PLC writes the acknowledgement when the mailbox is
written; the client reads it back (FC 3) and checks the id.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from typing import Any

from foodvision.plc.actions import FRAME_WORDS, Action, encode

__all__ = ["ModbusLayout", "ModbusTransport", "serve_plc", "words_to_registers", "registers_to_words"]


@dataclass(frozen=True)
class ModbusLayout:
    """Holding-register addresses of the PLC interface (see the module docstring).

    Parameters
    ----------
    count : int
        Encoder count (2 registers).
    epoch : int
        Epoch (2 registers).
    drive : int
        Simulation drive: count and rate (4 registers).
    mailbox : int
        Command mailbox (16 registers).
    ack : int
        Acknowledgement (10 registers).
    unit : int
        Modbus device (unit) id.
    size : int
        Registers the simulator serves (from 0).
    """

    count: int = 0
    epoch: int = 2
    drive: int = 4
    mailbox: int = 16
    ack: int = 48
    unit: int = 1
    size: int = 64

    def __post_init__(self) -> None:
        spans = {"count": (self.count, 2), "epoch": (self.epoch, 2), "drive": (self.drive, 4),
                 "mailbox": (self.mailbox, 2 * FRAME_WORDS), "ack": (self.ack, 10)}
        used: dict[int, str] = {}
        for name, (a, n) in spans.items():
            if not isinstance(a, int) or a < 0 or a + n > self.size:
                raise ValueError(f"ModbusLayout.{name} must be an address with {n} registers "
                                 f"inside 0..{self.size - 1}, got {a!r}")
            for r in range(a, a + n):
                if r in used:
                    raise ValueError(f"ModbusLayout.{name} overlaps ModbusLayout.{used[r]} at register {r}: move one")
                used[r] = name


def words_to_registers(words: list[int]) -> list[int]:
    """32-bit words to 16-bit registers, high first."""
    out = []
    for w in words:
        w = int(w) & 0xFFFFFFFF
        out += [w >> 16, w & 0xFFFF]
    return out


def registers_to_words(regs: list[int]) -> list[int]:
    """Inverse of :func:`words_to_registers`."""
    return [(int(regs[i]) << 16) | int(regs[i + 1]) for i in range(0, len(regs) - 1, 2)]


@contextlib.asynccontextmanager
async def serve_plc(core: Any, host: str, port: int, layout: ModbusLayout | None = None):
    """Serve ``core`` (:class:`~foodvision.plc.simulator.PlcCore`) over Modbus TCP while the context is open."""
    from pymodbus.server import ModbusTcpServer
    from pymodbus.simulator import DataType, SimData, SimDevice

    lay = layout or ModbusLayout()

    def put(regs: list[int], start: int, addr: int, words: list[int]) -> None:
        r = words_to_registers(words)
        regs[addr - start:addr - start + len(r)] = r

    async def action(function_code: int, start_address: int, address: int, count: int,
                     current_registers: list[int], set_values: list[int] | None) -> None:
        regs = current_registers
        if set_values is None:                       # a read: refresh the live values
            put(regs, start_address, lay.count, [core.count])
            put(regs, start_address, lay.epoch, [core.epoch])
            return None
        vals = list(set_values)
        if address == lay.mailbox and len(vals) == 2 * FRAME_WORDS:
            words = registers_to_words(vals)
            status, arrival, epoch = core.submit(words)
            put(regs, start_address, lay.ack, [words[0], words[1], status, arrival, epoch])
        elif address == lay.drive and len(vals) == 4:
            tick, rate = registers_to_words(vals)
            core.drive(tick, rate)
        return None

    device = SimDevice(id=lay.unit, simdata=[SimData(0, count=lay.size, values=0, datatype=DataType.REGISTERS)],
                       action=action)
    server = ModbusTcpServer(device, address=(host, int(port)))
    await server.serve_forever(background=True)
    try:
        yield server
    finally:
        await server.shutdown()


class ModbusTransport:
    """Client side: send action frames to a PLC over Modbus TCP (synchronous; used by the link's thread).

    Parameters
    ----------
    host : str
    port : int
    layout : ModbusLayout, optional
    timeout_s : float
        Per-request timeout.
    """

    protocol = "modbus"

    def __init__(self, host: str, port: int, layout: ModbusLayout | None = None, *, timeout_s: float = 1.0) -> None:
        self.host, self.port = str(host), int(port)
        self.layout = layout or ModbusLayout()
        self.timeout_s = float(timeout_s)
        self._client: Any = None

    def connect(self) -> int:
        """Open the connection; return the PLC's epoch.  Raises ``ConnectionError`` when unreachable."""
        from pymodbus.client import ModbusTcpClient

        self.close()
        c = ModbusTcpClient(self.host, port=self.port, timeout=self.timeout_s, retries=0, reconnect_delay=0)
        if not c.connect():
            c.close()
            raise ConnectionError(f"no Modbus TCP server at {self.host}:{self.port}")
        self._client = c
        return self._read(self.layout.epoch, 1)[0]

    def _read(self, addr: int, n_words: int) -> list[int]:
        from pymodbus.exceptions import ModbusException

        if self._client is None:
            raise ConnectionError("not connected")
        try:
            rr = self._client.read_holding_registers(addr, count=2 * n_words, device_id=self.layout.unit)
        except (ModbusException, OSError) as exc:
            raise ConnectionError(f"Modbus read failed: {exc}") from exc
        if rr.isError():
            raise ConnectionError(f"Modbus read of register {addr} refused: {rr}")
        return registers_to_words(list(rr.registers))

    def _write(self, addr: int, words: list[int]) -> None:
        from pymodbus.exceptions import ModbusException

        if self._client is None:
            raise ConnectionError("not connected")
        try:
            wr = self._client.write_registers(addr, words_to_registers(words), device_id=self.layout.unit)
        except (ModbusException, OSError) as exc:
            raise ConnectionError(f"Modbus write failed: {exc}") from exc
        if wr.isError():
            raise ConnectionError(f"Modbus write of register {addr} refused: {wr}")

    def send(self, action: Action) -> tuple[int, int, int]:
        """Write one action to the mailbox and read its acknowledgement: ``(status, arrival_count, epoch)``."""
        words = encode(action)
        self._write(self.layout.mailbox, words)
        hi, lo, status, arrival, epoch = self._read(self.layout.ack, 5)
        if (hi << 32 | lo) != action.action_id:
            raise ConnectionError(f"acknowledgement is for action {hi << 32 | lo}, expected {action.action_id}")
        return int(status), int(arrival), int(epoch)

    def read_count(self) -> int:
        """The PLC's encoder count."""
        return self._read(self.layout.count, 1)[0]

    def drive(self, tick: int, rate: float = 0.0) -> None:
        """Simulation only: drive the simulator's encoder."""
        self._write(self.layout.drive, [int(tick), int(rate)])

    def close(self) -> None:
        if self._client is not None:
            with contextlib.suppress(Exception):
                self._client.close()
            self._client = None
