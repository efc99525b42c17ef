"""Which reply answers which request, and what becomes of everything else the device sends. No I/O.

The VN-100 interleaves asynchronous output, binary packets and line noise with its replies, and a
reply to a retransmit may arrive after the client gave up on it. ``Inbox`` cuts the bytes read into
packets and keeps asynchronous messages in a bounded queue that counts what it dropped; ``Matcher``
judges each packet against the request waiting for its answer (matched by command and register id)
and remembers the retransmits abandoned, so that a late answer to one is not taken for the next
request's. The client (``vnhost.device``) does the reading, writing and waiting; times are passed in.
"""

import logging
from collections import deque

from .binary import StreamSplitter, message as binary_message
from .errors import FramingError, ParseError, ProtocolError
from .protocol import COMMANDS, parse_async, parse_error_code, parse_int, parse_packet

log = logging.getLogger(__name__)

#: Codes the device sends on its own, not in answer to a request.
UNSOLICITED_ERRORS = (1, 10, 11, 255)
#: How long a reply to an abandoned retransmit may still turn up, in seconds.
STALE_WINDOW = 1.0

# What a packet is to the request waiting (Matcher.judge).
REPLY = "reply"              # its answer
MAYBE_LATE = "maybe late"    # looks like its answer, but an abandoned retransmit's may still be due
FAILED = "failed"            # $VNERR in answer to it: a DeviceError with that code
RESEND = "resend"            # $VNERR 3, the device saw a bad checksum: send the request again
NOTICE = "notice"            # $VNERR the device sends on its own (UNSOLICITED_ERRORS)
OTHER = "other reply"        # the answer to some other request
ASYNC = "async"              # asynchronous output


def request_key(cmd, first_field=None):
    """What a reply must match: the command, and the register id for RRG and WRG."""
    if cmd in ("RRG", "WRG") and first_field is not None:
        return (cmd, int(first_field))
    return (cmd, None)


def reply_key(packet):
    """``request_key`` of the request ``packet`` answers (register id -1 when unreadable)."""
    if packet.cmd in ("RRG", "WRG"):
        try:
            return (packet.cmd, parse_int(packet.fields[0]))
        except (IndexError, ParseError):
            return (packet.cmd, -1)
    return (packet.cmd, None)


def error_code(packet):
    """The code of a ``$VNERR`` packet; ProtocolError when unreadable."""
    try:
        return parse_error_code(packet.fields[0])
    except (IndexError, ParseError):
        raise ProtocolError("unreadable error message VNERR,{}".format(",".join(packet.fields))) from None


class Matcher:
    """Judges packets against the request waiting; remembers abandoned retransmits for ``window`` s."""

    def __init__(self, window=STALE_WINDOW):
        self.window = window
        self._stale = {}    # key -> [answers still possibly due, until when]

    def judge(self, key, packet, now):
        """(verdict, error code or None) for ``packet`` while the request ``key`` waits."""
        if packet.cmd == "ERR":
            code = error_code(packet)
            if code in UNSOLICITED_ERRORS:
                return NOTICE, code
            return (RESEND if code == 3 else FAILED), code
        if reply_key(packet) == key:
            return (MAYBE_LATE if self._consume(key, now) else REPLY), None
        if packet.cmd in COMMANDS:
            return OTHER, None
        return ASYNC, None

    def abandon(self, key, count, now):
        """``count`` sendings of ``key`` went unanswered: their answers may still arrive a while."""
        if count > 0:
            self._stale[key] = [count, now + self.window]

    def _consume(self, key, now):
        entry = self._stale.get(key)
        if entry is None:
            return False
        if entry[1] < now or entry[0] <= 0:
            del self._stale[key]
            return False
        entry[0] -= 1
        return True

    def clear(self):
        self._stale.clear()


class Inbox:
    """Bytes from the device in; packets to judge, and a bounded queue of asynchronous messages, out.

    Binary output (registers 75-77) is never a reply: its packets go straight to the queue. Lines
    and packets that do not parse are counted in ``malformed``; messages pushed out of a full queue
    in ``dropped``.
    """

    def __init__(self, capacity=1024):
        self.capacity = capacity
        self.packets = deque()
        self.messages = deque()
        self.dropped = 0
        self.malformed = 0
        self._splitter = StreamSplitter()

    def feed(self, data, now):
        """Take in bytes received at ``now``."""
        if not data:
            return
        lines, packets = self._splitter.feed(data)
        for line in lines:
            try:
                self.packets.append(parse_packet(line))
            except FramingError as exc:
                self.malformed += 1
                log.debug("skipped a malformed line: %s", exc)
        for packet in packets:
            try:
                self._queue(binary_message(packet, now))
            except (FramingError, ValueError) as exc:
                self.malformed += 1
                log.debug("skipped a binary packet: %s", exc)

    def next_packet(self):
        """The oldest packet not yet judged, or None."""
        return self.packets.popleft() if self.packets else None

    def queue_async(self, packet, now):
        """Queue an asynchronous text packet as a message (counted as malformed if it does not parse)."""
        try:
            message = parse_async(packet, now)
        except ParseError as exc:
            self.malformed += 1
            log.debug("skipped an asynchronous line: %s", exc)
            return
        self._queue(message)

    def drain(self, now):
        """With no request waiting: queue the asynchronous packets, drop replies and errors."""
        while self.packets:
            packet = self.packets.popleft()
            if packet.cmd == "ERR":
                log.debug("unattributed error message VNERR,%s", ",".join(packet.fields))
            elif packet.cmd not in COMMANDS:
                self.queue_async(packet, now)

    def _queue(self, message):
        if len(self.messages) >= self.capacity:
            self.messages.popleft()
            self.dropped += 1
        self.messages.append(message)

    def restart(self):
        """Forget a partial packet (the port's rate changed: what follows starts afresh)."""
        self._splitter.reset()

    def clear(self):
        """Forget everything not yet taken (the port was opened again)."""
        self._splitter.reset()
        self.packets.clear()
        self.messages.clear()
