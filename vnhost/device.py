"""The client of the VN-100: ``Device``, its register reads and writes and its commands.

``Device.open(port)`` takes what the user names with ``--port``: a device path (locked exclusively)
or any pyserial URL (``socket://``, ``rfc2217://``, the simulator's ``vnsim://``); a
``port.Transport`` opens it and owns the serial, the locks and the clock. Each request has a
deadline per attempt and a bounded number of retransmits; which packet answers it is
``vnhost.matcher``'s rule. ``$VNERR`` becomes ``DeviceError`` carrying the code,
a failing port ``PortError`` (the transport's). Asynchronous lines go to a bounded queue that
counts what it had to drop. Writes are verified against the device's reply and a read-back, within
the precision the device prints. This module does not import pyserial.
"""

import logging

from .errors import ConfigError, DeviceError, NoResponseError, ProtocolError, WriteVerifyError
from .matcher import ASYNC, FAILED, MAYBE_LATE, NOTICE, OTHER, RESEND, Inbox, Matcher, request_key
from .port import Transport
from .protocol import CHECKSUM_16, CHECKSUM_8, field_resolution, frame
from .registers import (CommunicationProtocolControl, DeviceInfo, FirmwareVersion, HardwareRevision,
                        MagCalControl, ModelNumber, SerialBaudRate, SerialNumber, firmware_generation,
                        register_class)

__all__ = ["Device", "DETECT_ORDER", "ATTEMPT_TIMEOUT", "RETRIES", "LONG_TIMEOUT"]

log = logging.getLogger(__name__)

#: The order in which baud rates are tried, most likely first.
DETECT_ORDER = (115200, 921600, 230400, 460800, 57600, 128000, 38400, 19200, 9600)

#: Seconds to wait for one reply before retransmitting (VectorNav's libraries: 200-500 ms).
ATTEMPT_TIMEOUT = 0.25
#: Retransmits after the first attempt.
RETRIES = 3
#: Deadline of WNV, which takes the device a while.
LONG_TIMEOUT = 2.5


class Device:
    """A VN-100 on an open ``transport`` (``port.Transport``). Use ``Device.open(port)`` to make one.

    ``port`` is what it was opened as (None when made from a serial), ``serial`` the transport's
    open serial, ``clock`` the transport's.
    """

    def __init__(self, transport, attempt_timeout=ATTEMPT_TIMEOUT, retries=RETRIES, async_queue=1024):
        self.transport = transport
        self.clock = transport.clock
        self.attempt_timeout = attempt_timeout
        self.retries = retries
        self.checksum = CHECKSUM_8
        self.generation = None
        self.info = None
        self.inbox = Inbox(async_queue)
        self.matcher = Matcher()

    @property
    def port(self):
        return self.transport.name

    @property
    def serial(self):
        return self.transport.serial

    @property
    def async_messages(self):
        """The queue of asynchronous messages (AsyncMessage, or binary ones), oldest first."""
        return self.inbox.messages

    @property
    def async_dropped(self):
        """Messages pushed out of the full queue."""
        return self.inbox.dropped

    @property
    def malformed(self):
        """Lines and packets that did not parse."""
        return self.inbox.malformed

    # ---- opening and closing -------------------------------------------------------------------

    @classmethod
    def open(cls, port, baud=None, lock=True, connect=True, **kwargs):
        """Open ``port`` and, with ``connect``, find the baud rate and identify the device."""
        device = cls(Transport.open(port, baud or 115200, lock), **kwargs)
        try:
            if connect:
                device.connect(baud)
        except BaseException:
            device.close()
            raise
        return device

    def close(self):
        self.transport.close()

    def reopen(self, port=None):
        """Close the port and open it again (a re-plugged cable: ``port``, or what it was opened as),
        find the baud rate and identify the device. Raises NoDeviceError while it is not back."""
        self.transport.reopen(port)
        self.inbox.clear()
        self.matcher.clear()
        self.checksum = CHECKSUM_8
        return self.connect(self.transport.baudrate)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def connect(self, baud=None):
        """Find a baud rate the device answers at (``baud`` first), then identify it."""
        self.detect_baud(baud)
        return self.identify()

    def detect_baud(self, baud=None):
        """Try ``baud`` (or the serial's rate), then each rate of DETECT_ORDER; return the one that answers."""
        first = baud or self.transport.baudrate or 115200
        rates = [first] + [b for b in DETECT_ORDER if b != first]
        garbled = False
        for i, rate in enumerate(rates):
            if i:
                log.debug("no answer at %d baud, trying %d", rates[i - 1], rate)
                self._set_baud(rate)
            try:
                self.transact("RRG", [1], retries=1)
                return rate
            except NoResponseError as exc:
                garbled = garbled or exc.garbled
            except DeviceError:
                return rate  # something that speaks the protocol answered
        self._set_baud(first)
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

    def _set_baud(self, rate):
        self.transport.baudrate = rate
        self.inbox.restart()

    # ---- requests ------------------------------------------------------------------------------

    def transact(self, cmd, fields=(), timeout=None, retries=None):
        """Send one request and return its reply Packet, retransmitting on silence and on error 3."""
        fields = [str(f) for f in fields]
        timeout = self.attempt_timeout if timeout is None else timeout
        retries = self.retries if retries is None else retries
        key = request_key(cmd, fields[0] if fields else None)
        request = frame(cmd, fields, self.checksum)
        describe = request.decode("ascii").strip()
        self.poll()
        sent = checksum_errors = 0
        malformed_before = self.malformed
        heard = False
        for _ in range(retries + 1):
            self.transport.write(request)
            sent += 1
            log.debug("-> %s", describe)
            deadline = self.clock.now() + timeout
            candidate = None  # a reply taken for a late one; ours after all if nothing else comes
            while True:
                packet = self._next_packet(deadline)
                if packet is None:
                    if candidate is not None:
                        self.matcher.abandon(key, sent - 1, self.clock.now())
                        return candidate
                    break
                heard = True
                verdict, code = self.matcher.judge(key, packet, self.clock.now())
                if verdict == NOTICE:
                    log.warning("device reports error %d (%s)", code, DeviceError.MEANINGS.get(code))
                elif verdict == RESEND:
                    checksum_errors += 1
                    log.debug("device saw a bad checksum in %s; retransmitting", describe)
                    break
                elif verdict == FAILED:
                    self.matcher.abandon(key, sent - 1, self.clock.now())
                    raise DeviceError(code, describe)
                elif verdict == MAYBE_LATE:
                    log.debug("set aside a reply that may be late, to an earlier %s", describe)
                    candidate = packet
                elif verdict == OTHER:
                    log.debug("ignored a reply to another request: VN%s", packet.cmd)
                elif verdict == ASYNC:
                    self.inbox.queue_async(packet, self.clock.now())
                else:   # REPLY
                    self.matcher.abandon(key, sent - 1, self.clock.now())
                    log.debug("<- %s", ",".join((packet.cmd,) + packet.fields))
                    return packet
        self.matcher.abandon(key, sent, self.clock.now())
        if checksum_errors:
            raise DeviceError(3, describe)
        if self.malformed > malformed_before and not heard:
            raise NoResponseError("no valid reply to {}: the device's output is garbled ({} malformed "
                                  "lines; wrong baud rate?)".format(describe, self.malformed - malformed_before),
                                  garbled=True)
        raise NoResponseError("no reply to {} after {} attempt(s) of {:.2f} s".format(describe, sent, timeout))

    # ---- reading the stream --------------------------------------------------------------------

    def _next_packet(self, deadline):
        """The next parsed packet, or None when ``deadline`` passes first."""
        while True:
            packet = self.inbox.next_packet()
            if packet is not None:
                return packet
            if self.clock.now() >= deadline:
                return None
            self.inbox.feed(self.transport.read(wait=True), self.clock.now())

    def poll(self):
        """Take in what has arrived, without waiting; queue asynchronous lines. Returns their count."""
        self.inbox.feed(self.transport.read(wait=False), self.clock.now())
        self.inbox.drain(self.clock.now())
        return len(self.async_messages)

    def read_async(self, timeout=1.0):
        """The oldest queued asynchronous message, waiting up to ``timeout``; None if none came."""
        deadline = self.clock.now() + timeout
        while True:
            self.inbox.drain(self.clock.now())
            if self.async_messages:
                return self.async_messages.popleft()
            if self.clock.now() >= deadline:
                return None
            self.inbox.feed(self.transport.read(wait=True), self.clock.now())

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
            self._set_baud(value.baud)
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

