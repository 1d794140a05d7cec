"""A real pymodbus server in front of a register-mapped simulator (the turntable's or the
chamber's): TCP on loopback, or RTU over a pseudo-terminal pair, on its own asyncio loop
in a background thread."""

from __future__ import annotations

import asyncio
import collections
import logging
import threading
import time
from collections.abc import Collection, Mapping
from typing import Any, Protocol

from pymodbus.constants import ExcCodes
from pymodbus.exceptions import NoSuchIdException
from pymodbus.framer import FramerType
from pymodbus.pdu import ModbusPDU
from pymodbus.server import ModbusSerialServer, ModbusTcpServer
from pymodbus.simulator import DataType, SimData, SimDevice

from drivers.sim.pty_pair import NullModem

READ_INPUT, READ_HOLDING = 4, 3


class RegisterMap(Protocol):
    """The part of a device profile the server needs."""

    @property
    def device_id(self) -> int: ...
    @property
    def holding(self) -> Mapping[str, int]: ...
    @property
    def inputs(self) -> Mapping[str, int]: ...


class RegisterDevice(Protocol):
    """A simulated controller: its profile, holding image, input image and faults."""

    @property
    def profile(self) -> RegisterMap: ...
    @property
    def faults(self) -> Collection[str]: ...
    @property
    def hr(self) -> list[int]: ...

    def input_registers(self) -> list[int]: ...
    def write_holding(self, address: int, values: list[int]) -> list[int]: ...


class ModbusSimServer:
    """Serve a simulated controller over Modbus TCP (`transport='tcp'`) or RTU on a pty."""

    def __init__(self, sim: RegisterDevice, transport: str = "tcp",
                 host: str = "127.0.0.1", port: int = 0, baud: int = 115200,
                 name: str = "turntable") -> None:
        if transport not in ("tcp", "rtu"):
            raise ValueError(f"transport must be 'tcp' or 'rtu', got {transport!r}")
        self.sim = sim
        self.transport = transport
        self.host = host
        self.port = port
        self.baud = baud
        self.name = name                 # for messages and the thread's name
        self.serial_path = ""            # the client's end of the pty pair (rtu)
        self._modem: NullModem | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: Any = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        # Every request that reached the server, answered or not: (monotonic time,
        # function code, address, registers written), so tests can see e.g. a stop sent
        # to a controller that had gone silent.
        self.received: collections.deque[tuple[float, int, int, tuple[int, ...]]] = \
            collections.deque(maxlen=10000)
        # pymodbus logs the simulator's deliberate faults; keep them off stderr unless the
        # application configures logging itself.
        logging.getLogger("pymodbus").addHandler(logging.NullHandler())

    # --- pymodbus glue -------------------------------------------------------------
    def _device(self) -> SimDevice:
        prof = self.sim.profile
        n_hr = max(prof.holding.values()) + 2
        n_ir = max(prof.inputs.values()) + 2
        bits = [SimData(0, values=False, datatype=DataType.BITS)]
        return SimDevice(
            id=prof.device_id,
            simdata=(bits, list(bits),
                     [SimData(0, count=n_hr, values=0, datatype=DataType.REGISTERS)],
                     [SimData(0, count=n_ir, values=0, datatype=DataType.REGISTERS)]),
            action=self._action,
        )

    async def _action(self, func_code: int, start: int, address: int, count: int,
                      registers: list[int], set_values: list[int] | list[bool] | None
                      ) -> ExcCodes | None:
        sim = self.sim
        if "silence" in sim.faults:
            raise NoSuchIdException("silent")   # with ignore_missing_devices: no answer
        if "modbus_exception" in sim.faults:
            return ExcCodes.DEVICE_FAILURE
        if func_code == READ_INPUT:
            image = sim.input_registers()
            registers[: len(image)] = image
        elif func_code == READ_HOLDING:
            registers[: len(sim.hr)] = sim.hr
        elif set_values is not None:
            stored = sim.write_holding(address, [int(v) for v in set_values])
            set_values[:] = stored  # type: ignore[assignment]
        return None

    def _trace(self, sending: bool, pdu: ModbusPDU) -> ModbusPDU:
        if not sending:
            regs = tuple(getattr(pdu, "registers", ()) or ())
            self.received.append((time.monotonic(), pdu.function_code,
                                  int(getattr(pdu, "address", 0)), regs))
        return pdu

    def writes(self, address: int, since: float = 0.0) -> list[tuple[int, ...]]:
        """Registers written starting at `address` after monotonic time `since`."""
        return [regs for t, fc, addr, regs in list(self.received)
                if t >= since and fc in (6, 16) and addr == address]

    async def _serve(self) -> None:
        device = self._device()
        try:
            if self.transport == "tcp":
                self._server = ModbusTcpServer(device, address=(self.host, self.port),
                                               ignore_missing_devices=True,
                                               trace_pdu=self._trace)
            else:
                self._server = ModbusSerialServer(device, framer=FramerType.RTU,
                                                  port=self._modem_path(), baudrate=self.baud,
                                                  ignore_missing_devices=True,
                                                  trace_pdu=self._trace)
            await self._server.serve_forever(background=True)
            if self.transport == "tcp":
                self.port = self._server.transport.sockets[0].getsockname()[1]
        except BaseException as exc:  # reported to start()'s caller
            self._error = exc
        finally:
            self._ready.set()

    def _modem_path(self) -> str:
        assert self._modem is not None
        return self._modem.path_a

    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        asyncio.set_event_loop(loop)
        loop.create_task(self._serve())
        try:
            loop.run_forever()
        finally:
            loop.run_until_complete(loop.shutdown_asyncgens())
            loop.close()

    # --- life cycle ----------------------------------------------------------------
    def start(self) -> ModbusSimServer:
        """Start serving; returns once the server listens (port known for TCP)."""
        if self.transport == "rtu":
            self._modem = NullModem()
            self.serial_path = self._modem.path_b
        self._thread = threading.Thread(target=self._run, name=f"modbus-sim-{self.name}",
                                        daemon=True)
        self._thread.start()
        if not self._ready.wait(10) or self._error:
            self.stop()
            raise RuntimeError(f"simulated {self.name} did not start: {self._error}")
        return self

    def stop(self) -> None:
        """Shut the server, its loop and thread (and the pty pair) down."""
        loop, thread = self._loop, self._thread
        if loop is not None and thread is not None and thread.is_alive():
            async def _shutdown() -> None:
                if self._server is not None:
                    await self._server.shutdown()
                await asyncio.sleep(0.05)   # let closed transports finish their callbacks
                tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
                for t in tasks:
                    t.cancel()
                await asyncio.gather(*tasks, return_exceptions=True)
                asyncio.get_running_loop().stop()

            asyncio.run_coroutine_threadsafe(_shutdown(), loop)
            thread.join(timeout=5)
        self._thread = None
        if self._modem is not None:
            self._modem.close()
            self._modem = None

    @property
    def address(self) -> str:
        """Where a client connects: 'host:port' (tcp) or the pty path (rtu)."""
        return f"{self.host}:{self.port}" if self.transport == "tcp" else self.serial_path

    def __enter__(self) -> ModbusSimServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


# The name the turntable's callers know it by.
ModbusTurntableServer = ModbusSimServer
