"""The serial client of the VN-100: the one module that imports pyserial.

``Device.open(url)`` takes any pyserial URL: a device path (locked exclusively), ``socket://``,
``rfc2217://``, or the simulator ``vnsim://``. Requests are matched to replies by command and register
id while asynchronous output keeps arriving; each attempt has a deadline and a bounded number of
retransmits; a late reply to an earlier retransmit is recognised and not taken for a new request.
``$VNERR`` becomes ``DeviceError`` carrying the code. Asynchronous lines go to a bounded queue that
counts what it had to drop. Writes are verified against the device's reply and a read-back, within
the precision the device prints.
"""

import errno
import logging
import os
import sys
import time
from collections import deque, namedtuple

import serial

from .binary import StreamSplitter, message as binary_message
from .errors import (ConfigError, DeviceError, FramingError, NoDeviceError, NoResponseError, ParseError,
                     PortBusyError, PortError, ProtocolError, WriteVerifyError)
from .protocol import (CHECKSUM_16, CHECKSUM_8, COMMANDS, field_resolution, frame,
                       parse_async, parse_error_code, parse_int, parse_packet)
from .registers import (CommunicationProtocolControl, FirmwareVersion, HardwareRevision, MagCalControl,
                        ModelNumber, SerialBaudRate, SerialNumber, firmware_generation, register_class)

if "vnhost.urlhandler" not in serial.protocol_handler_packages:
    serial.protocol_handler_packages.append("vnhost.urlhandler")

log = logging.getLogger(__name__)

#: The order in which baud rates are tried, most likely first.
DETECT_ORDER = (115200, 921600, 230400, 460800, 57600, 128000, 38400, 19200, 9600)

#: Seconds to wait for one reply before retransmitting (VectorNav's libraries: 200-500 ms).
ATTEMPT_TIMEOUT = 0.25
#: Retransmits after the first attempt.
RETRIES = 3
#: Deadline of WNV, RFS and RST, which take the device a while.
LONG_TIMEOUT = 2.5
#: How long a reply to an abandoned retransmit may still turn up, in seconds.
STALE_WINDOW = 1.0
#: Poll interval of the reader.
POLL = 0.02
#: Codes the device sends on its own, not in answer to a request.
UNSOLICITED_ERRORS = (1, 10, 11, 255)

DeviceInfo = namedtuple("DeviceInfo", "model hardware_revision serial_number firmware generation")


class WallClock:
    """Monotonic wall time: the clock of a real port."""

    virtual = False
    speed = 1.0

    @staticmethod
    def now():
        return time.monotonic()

    @staticmethod
    def sleep(seconds):
        if seconds > 0:
            time.sleep(seconds)


class Device:
    """A VN-100 on an open pyserial-like ``port``. Use ``Device.open(url)`` to make one."""

    def __init__(self, port, clock=None, attempt_timeout=ATTEMPT_TIMEOUT, retries=RETRIES,
                 async_queue=1024):
        self.port = port
        self.clock = clock or getattr(port, "vn_clock", None) or WallClock()
        self.attempt_timeout = attempt_timeout
        self.retries = retries
        self.checksum = CHECKSUM_8
        self.generation = None
        self.info = None
        self.async_messages = deque()
        self.async_capacity = async_queue
        self.async_dropped = 0
        self.malformed = 0
        self._splitter = StreamSplitter()   # ASCII lines, and binary packets (registers 75-77)
        self._packets = deque()
        self._stale = {}
        self.url = None               # what it was opened as, for reopen()
        port.timeout = POLL

    # ---- opening and closing -------------------------------------------------------------------

    @classmethod
    def open(cls, url, baud=None, lock=True, connect=True, **kwargs):
        """Open ``url`` and, with ``connect``, find the baud rate and identify the device."""
        port = open_port(url, baud or 115200, lock)
        device = cls(port, **kwargs)
        device.url = url
        try:
            if connect:
                device.connect(baud)
        except BaseException:
            device.close()
            raise
        return device

    def close(self):
        try:
            release_port(self.port)
        except (OSError, serial.SerialException):
            pass

    def reopen(self, path=None):
        """Close the port and open the same path again (a re-plugged cable: a USB adapter that
        re-enumerated comes back under its /dev/serial/by-id name), find the baud rate and identify
        the device. Raises NoDeviceError while it is not back."""
        path = path or self.url
        try:
            release_port(self.port)
        except (OSError, serial.SerialException):
            pass
        try:
            self.port.open()
        except (OSError, serial.SerialException, PortError) as exc:
            raise NoDeviceError("the port did not come back: {}".format(exc)) from None
        if path and "://" not in path and getattr(self.port, "exclusive", False):
            _claim(self.port, path)
        self.port.timeout = POLL
        self._splitter.reset()
        self._packets.clear()
        self._stale.clear()
        self.async_messages.clear()
        self.checksum = CHECKSUM_8
        return self.connect(getattr(self.port, "baudrate", None))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def connect(self, baud=None):
        """Find a baud rate the device answers at (``baud`` first), then identify it."""
        self.detect_baud(baud)
        return self.identify()

    def detect_baud(self, baud=None):
        """Try ``baud`` (or the port's rate), then each rate of DETECT_ORDER; return the one that answers."""
        first = baud or getattr(self.port, "baudrate", 115200)
        rates = [first] + [b for b in DETECT_ORDER if b != first]
        garbled = False
        for i, rate in enumerate(rates):
            if i:
                log.debug("no answer at %d baud, trying %d", rates[i - 1], rate)
                self._set_port_baud(rate)
            try:
                self.transact("RRG", [1], retries=1)
                return rate
            except NoResponseError as exc:
                garbled = garbled or "garbled" in str(exc)
            except DeviceError:
                return rate  # something that speaks the protocol answered
        self._set_port_baud(first)
        if garbled:
            raise ProtocolError("the device answers but nothing it sends parses at any baud rate")
        raise NoResponseError("no answer from the device at any baud rate ({})".format(
            ", ".join(str(r) for r in rates)))

    def identify(self):
        """Read model, hardware revision, serial number and firmware; learn the register 44 enums."""
        model = self.read_register(ModelNumber).model
        firmware = self.read_register(FirmwareVersion).version
        self.generation = firmware_generation(firmware)
        revision, serial_number, control = (self._identity(cls) for cls in (
            HardwareRevision, SerialNumber, CommunicationProtocolControl))
        if control is not None and control.serial_checksum == CommunicationProtocolControl.CHECKSUM_CRC16:
            self.checksum = CHECKSUM_16
        self.info = DeviceInfo(model, revision and revision.revision,
                               serial_number and serial_number.serial_number, firmware, self.generation)
        return self.info

    def _identity(self, cls):
        value = self.read_optional(cls)
        if value is None:
            log.warning("register %d (%s) is not on this device", cls.id, cls.title)
        return value

    def read_optional(self, reg):
        """Like ``read_register``, but None where this model lacks the register (error 4 or 8)."""
        try:
            return self.read_register(reg)
        except DeviceError as exc:
            if exc.code in (4, 8):
                return None
            raise

    def _set_port_baud(self, rate):
        try:
            self.port.baudrate = rate
        except (ValueError, OSError, serial.SerialException) as exc:
            raise PortError("cannot set {} baud on the port: {}".format(rate, exc)) from None
        self._splitter.reset()

    # ---- requests ------------------------------------------------------------------------------

    def transact(self, cmd, fields=(), timeout=None, retries=None):
        """Send one request and return its reply Packet, retransmitting on silence and on error 3."""
        fields = [str(f) for f in fields]
        timeout = self.attempt_timeout if timeout is None else timeout
        retries = self.retries if retries is None else retries
        key = self._key(cmd, fields[0] if fields else None)
        request = frame(cmd, fields, self.checksum)
        describe = request.decode("ascii").strip()
        self.poll()
        sent = checksum_errors = 0
        malformed_before = self.malformed
        heard = False
        for _ in range(retries + 1):
            self._write(request)
            sent += 1
            log.debug("-> %s", describe)
            deadline = self.clock.now() + timeout
            candidate = None  # a reply taken for a late one; ours after all if nothing else comes
            while True:
                packet = self._next_packet(deadline)
                if packet is None:
                    if candidate is not None:
                        self._mark_stale(key, sent - 1)
                        return candidate
                    break
                heard = True
                if packet.cmd == "ERR":
                    code = self._error_code(packet)
                    if code in UNSOLICITED_ERRORS:
                        log.warning("device reports error %d (%s)", code, DeviceError.MEANINGS.get(code))
                        continue
                    if code == 3:
                        checksum_errors += 1
                        log.debug("device saw a bad checksum in %s; retransmitting", describe)
                        break
                    self._mark_stale(key, sent - 1)
                    raise DeviceError(code, describe)
                if self._key_of(packet) == key:
                    if self._consume_stale(key):
                        log.debug("set aside a reply that may be late, to an earlier %s", describe)
                        candidate = packet
                        continue
                    self._mark_stale(key, sent - 1)
                    log.debug("<- %s", ",".join((packet.cmd,) + packet.fields))
                    return packet
                if packet.cmd in COMMANDS:
                    log.debug("ignored a reply to another request: VN%s", packet.cmd)
                    continue
                self._queue_async(packet)
        self._mark_stale(key, sent)
        if checksum_errors:
            raise DeviceError(3, describe)
        if self.malformed > malformed_before and not heard:
            raise NoResponseError("no valid reply to {}: the device's output is garbled ({} malformed "
                                  "lines; wrong baud rate?)".format(describe, self.malformed - malformed_before))
        raise NoResponseError("no reply to {} after {} attempt(s) of {:.2f} s".format(describe, sent, timeout))

    @staticmethod
    def _key(cmd, first_field):
        if cmd in ("RRG", "WRG") and first_field is not None:
            return (cmd, int(first_field))
        return (cmd, None)

    @staticmethod
    def _key_of(packet):
        if packet.cmd in ("RRG", "WRG"):
            try:
                return (packet.cmd, parse_int(packet.fields[0]))
            except (IndexError, ParseError):
                return (packet.cmd, -1)
        return (packet.cmd, None)

    def _error_code(self, packet):
        try:
            return parse_error_code(packet.fields[0])
        except (IndexError, ParseError):
            raise ProtocolError("unreadable error message VNERR,{}".format(",".join(packet.fields))) from None

    def _mark_stale(self, key, count):
        if count > 0:
            self._stale[key] = [count, self.clock.now() + STALE_WINDOW]

    def _consume_stale(self, key):
        entry = self._stale.get(key)
        if entry is None:
            return False
        if entry[1] < self.clock.now() or entry[0] <= 0:
            del self._stale[key]
            return False
        entry[0] -= 1
        return True

    # ---- reading the stream --------------------------------------------------------------------

    def _write(self, data):
        try:
            self.port.write(data)
        except (OSError, serial.SerialException) as exc:
            raise PortError("cannot write to the port: {}".format(exc)) from None

    def _read_chunk(self):
        try:
            waiting = self.port.in_waiting
            return self.port.read(waiting or 1)
        except (OSError, serial.SerialException) as exc:
            raise PortError("cannot read from the port (device lost?): {}".format(exc)) from None

    def _next_packet(self, deadline):
        """The next parsed packet, or None when ``deadline`` passes first."""
        while not self._packets:
            if self.clock.now() >= deadline:
                return None
            self._ingest(self._read_chunk())
        return self._packets.popleft()

    def _ingest(self, data):
        if not data:
            return
        lines, packets = self._splitter.feed(data)
        for line in lines:
            try:
                self._packets.append(parse_packet(line))
            except FramingError as exc:
                self.malformed += 1
                log.debug("skipped a malformed line: %s", exc)
        for packet in packets:   # binary output is never a reply: straight to the asynchronous queue
            try:
                self._queue_message(binary_message(packet, self.clock.now()))
            except (FramingError, ValueError) as exc:
                self.malformed += 1
                log.debug("skipped a binary packet: %s", exc)

    def poll(self):
        """Take in what has arrived, without waiting; queue asynchronous lines. Returns their count."""
        try:
            waiting = self.port.in_waiting
            if waiting:
                self._ingest(self.port.read(waiting))
        except (OSError, serial.SerialException) as exc:
            raise PortError("cannot read from the port (device lost?): {}".format(exc)) from None
        while self._packets:
            packet = self._packets.popleft()
            if packet.cmd == "ERR":
                log.debug("unattributed error message VNERR,%s", ",".join(packet.fields))
            elif packet.cmd not in COMMANDS:
                self._queue_async(packet)
        return len(self.async_messages)

    def _queue_async(self, packet):
        try:
            message = parse_async(packet, self.clock.now())
        except ParseError as exc:
            self.malformed += 1
            log.debug("skipped an asynchronous line: %s", exc)
            return
        self._queue_message(message)

    def _queue_message(self, message):
        if len(self.async_messages) >= self.async_capacity:
            self.async_messages.popleft()
            self.async_dropped += 1
        self.async_messages.append(message)

    def read_async(self, timeout=1.0):
        """The oldest queued asynchronous message, waiting up to ``timeout``; None if none came."""
        deadline = self.clock.now() + timeout
        while not self.async_messages:
            if self._packets:
                packet = self._packets.popleft()
                if packet.cmd not in COMMANDS and packet.cmd != "ERR":
                    self._queue_async(packet)
                continue
            if self.clock.now() >= deadline:
                return None
            self._ingest(self._read_chunk())
        return self.async_messages.popleft()

    # ---- registers -----------------------------------------------------------------------------

    def read_register(self, reg):
        """Read a register (class, id or name) and return its typed value."""
        cls = register_class(reg)
        packet = self.transact("RRG", [cls.id])
        return cls.decode(packet.fields[1:])

    def write_register(self, value, verify=True):
        """Write a register value; check the device's echo and, with ``verify``, a read-back.

        Returns the value read back (or echoed). Raises WriteVerifyError on a mismatch.
        """
        cls = type(value)
        if not cls.writable:
            raise ConfigError("register {} ({}) is read-only".format(cls.id, cls.title))
        fields = value.encode()
        value = cls.decode(fields)  # what is compared is what was sent, as the device will read it
        packet = self.transact("WRG", [cls.id] + fields)
        echoed = cls.decode(packet.fields[1:])
        skip = self._unreadable_fields(value)
        self._compare(value, echoed, packet.fields[1:], "echo", skip)
        if cls is SerialBaudRate:
            self._set_port_baud(value.baud)
        if cls is CommunicationProtocolControl:
            self.checksum = CHECKSUM_16 if value.serial_checksum == value.CHECKSUM_CRC16 else CHECKSUM_8
        if not verify:
            return echoed
        texts = self.transact("RRG", [cls.id]).fields[1:]
        readback = cls.decode(texts)
        self._compare(value, readback, texts, "read-back", skip)
        return readback

    @staticmethod
    def _unreadable_fields(value):
        # HSIMode 2 (reset) never reads back as 2.
        if isinstance(value, MagCalControl) and value.hsi_mode == 2:
            return {0}
        return set()

    @staticmethod
    def _compare(wanted, got, texts, what, skip=()):
        want, have = wanted.flat(), got.flat()
        texts = [t for t in texts][:len(have)]
        bad = []
        for i, (a, b) in enumerate(zip(want, have)):
            if i in skip:
                continue
            if isinstance(a, str) or isinstance(b, str):
                ok = str(a).strip() == str(b).strip()
            else:
                tolerance = field_resolution(texts[i]) + 2.0 ** -22 * max(abs(a), abs(b)) + 1e-12
                ok = abs(a - b) <= tolerance
            if not ok:
                bad.append("field {}: wrote {!r}, {} {!r}".format(i + 1, a, what, b))
        if len(want) != len(have):
            bad.append("wrote {} fields, {} has {}".format(len(want), what, len(have)))
        if bad:
            raise WriteVerifyError("register {} ({}) did not read back as written: {}".format(
                type(wanted).id, type(wanted).title, "; ".join(bad)))

    # ---- commands ------------------------------------------------------------------------------

    def write_settings(self):
        """WNV: persist the current registers to flash (send it while the sensor is still)."""
        self.transact("WNV", timeout=LONG_TIMEOUT)

    def reset(self):
        """RST: reboot; registers reload from flash. Returns once the device answers again."""
        self.transact("RST", timeout=LONG_TIMEOUT, retries=0)
        self._await_reboot()

    def restore_factory_settings(self):
        """RFS: factory settings (115200 baud), then a reboot."""
        self.transact("RFS", timeout=LONG_TIMEOUT, retries=0)
        self._set_port_baud(115200)
        self._await_reboot()

    def _await_reboot(self):
        deadline = self.clock.now() + 2 * LONG_TIMEOUT
        self.clock.sleep(1.0)
        while True:
            try:
                self.transact("RRG", [1], retries=0)
                return
            except NoResponseError:
                if self.clock.now() >= deadline:
                    raise NoResponseError("the device did not come back after its reset") from None

    def pause_async(self):
        """ASY,0: stop asynchronous output on this port (registers unchanged)."""
        self.transact("ASY", [0])
        self.async_messages.clear()

    def resume_async(self):
        """ASY,1: resume asynchronous output."""
        self.transact("ASY", [1])

    def known_disturbance(self, present):
        """KMD: tell the device a known magnetic disturbance is present (pauses the estimator)."""
        self.transact("KMD", [1 if present else 0])


def _pid_file(path):
    """Where the holder of the lock on ``path`` writes its PID: an advisory lock cannot name its owner."""
    base = os.environ.get("XDG_RUNTIME_DIR") or "/tmp"
    name = os.path.realpath(path).strip("/").replace("/", "_")
    return os.path.join(base, "vnhost-{}.pid".format(name))


def _holder(path):
    try:
        with open(_pid_file(path)) as f:
            pid, _, command = f.read().strip().partition(" ")
        os.kill(int(pid), 0)
    except (OSError, ValueError):
        return "another process"
    return "process {} ({})".format(pid, command or "?")


def _claim(port, path):
    """Write our PID beside the lock; ``release_port`` removes it."""
    pid_file = _pid_file(path)
    try:
        with open(pid_file, "w") as f:
            f.write("{} {}\n".format(os.getpid(), " ".join(os.path.basename(a) if i == 0 else a
                                                           for i, a in enumerate(sys.argv))))
        port.vnhost_pid_file = pid_file
    except OSError:
        pass


def release_port(port):
    """Close a port opened by ``open_port`` and drop its PID file."""
    pid_file = getattr(port, "vnhost_pid_file", None)
    try:
        port.close()
    finally:
        if pid_file:
            try:
                with open(pid_file) as f:
                    mine = f.read().split(" ")[0] == str(os.getpid())
                if mine:
                    os.unlink(pid_file)
            except OSError:
                pass


def open_port(url, baud=115200, lock=True):
    """Open a pyserial port for ``url``, mapping failures to the vnhost exception family.

    A device path is locked exclusively (flock, released by the kernel when the process ends, so a
    stale lock never blocks) and the holder's PID is kept in a small file beside it so that a
    second vnhost can say who has the port."""
    is_path = "://" not in url
    if is_path and not os.path.exists(url):
        raise NoDeviceError("no serial port at {}".format(url))
    kwargs = {"baudrate": baud, "timeout": POLL}
    if is_path and lock:
        kwargs["exclusive"] = True
    try:
        port = serial.serial_for_url(url, **kwargs)
        if is_path and lock:
            _claim(port, url)
        return port
    except ValueError as exc:
        raise ConfigError("cannot open {}: {}".format(url, exc)) from None
    except serial.SerialException as exc:
        text = str(exc)
        said = "could not open port {}: ".format(url)
        if text.lower().startswith(said.lower()):  # pyserial's own prefix: the port is named once
            text = text[len(said):]
        if "exclusively lock" in text or getattr(exc, "errno", None) in (errno.EAGAIN, errno.EWOULDBLOCK):
            raise PortBusyError("port {} is in use by {}".format(url, _holder(url))) from None
        if getattr(exc, "errno", None) in (errno.ENOENT, errno.ENODEV, errno.ENXIO):
            raise NoDeviceError("no serial port at {}: {}".format(url, text)) from None
        if getattr(exc, "errno", None) in (errno.EACCES, errno.EPERM):
            raise PortError("permission denied on {} (is the user in the dialout group?)".format(url)) from None
        raise PortError("cannot open {}: {}".format(url, text)) from None
    except OSError as exc:
        raise PortError("cannot open {}: {}".format(url, exc)) from None
