"""Independent simulated VectorNav VN-100 (firmware generation 2.x), ASCII protocol only.

Written from the project's copy of the manual facts (shared/spec/vn100-protocol.md), AN012 and
shared/spec/calibration.md, as a test partner for a calibration host. The engine owns no clock and
no port: a transport feeds it bytes with a simulated time and collects the bytes it sends.

Manual facts followed:
- framing `$VN...*XX\r\n`; 8-bit XOR checksum or CRC-16/XMODEM (4 hex digits); `XX`/`XXXX` bypass;
  a `$` restarts a packet, bytes outside 0x20..0x7E drop it, more than 256 characters gives error 2;
- commands RRG, WRG, WNV (~500 ms, later commands answered afterwards), RFS, RST (reboot pause),
  ASY, KMD, TAR; `$VNERR,NN` (decimal, two digits) under register 30 ErrorMode 0/1/2;
- replies pad register ids to two digits; identity register 23 reads `1,0,0,0,1,0,0,0,1,0,0,0`;
  values are stored as float32; async/measurement number widths as in the verified YMR lines;
- register 44 per firmware 2.x: HSIMode 0 OFF / 1 RUN / 2 RESET (never read back: becomes 1),
  HSIOutput 1 NO_ONBOARD / 3 USE_ONBOARD, ConvergeRate 1..5, factory default 1,3,5;
- pipeline raw -> register 23 -> register 47 (only with HSIOutput 3); the on-board estimator
  sees the field after register 23; VNIMU and register 54 carry the uncompensated field;
- model m_comp = C (m - B) for registers 23 and 47; error 12 when the ASCII stream needs more
  than the baud rate (10 bits a character).

Physics (own design): raw mag = S R^T f_ned + H + noise with a general soft iron S (symmetric
stretch times a small rotation), accelerometer = R^T (a_lin - g_ned), gyro = body rate with
bias/noise/scale and optional sign or unit faults; motions hand / axes / car / still.

Options (all optional; an unknown key raises ValueError):
  seed 1; field 0.5 G; dip 60 deg; hard_iron (3, G) and soft_iron (9, row major) seeded if None;
  noise 0.001 G; accel_noise 0.01 m/s^2; hand_accel 0.3 m/s^2 RMS per axis (hand, axes);
  motion "hand" | "axes" | "car" | "still"; motion_start "reset" (still until the host writes
  register 44 with HSIMode 2) or seconds; turn_rate 60 deg/s; pauses 0 | 1 (hand only);
  gyro_noise 0.003 rad/s; gyro_bias 0.002 rad/s; gyro_scale 0; gyro_sign +1 | -1;
  gyro_units "rad" | "deg"; jitter_ms 0; burst_ms 0; clock_error 0;
  estimator "magnetometer" (symmetric C) | "gravity" (C also aligned with the vertical).
"""
import copy
import heapq
import math
import re
from bisect import bisect_right
from collections import deque

import numpy as np

G = 9.80665
BAUDS = (9600, 19200, 38400, 57600, 115200, 128000, 230400, 460800, 921600)
RATES = (1, 2, 4, 5, 10, 20, 25, 40, 50, 100, 200)
HEADERS = {1: "VNYPR", 8: "VNQMR", 10: "VNMAG", 11: "VNACC", 12: "VNGYR", 13: "VNMAR",
           14: "VNYMR", 19: "VNIMU"}
READ_ONLY = {1, 2, 3, 4, 8, 9, 15, 17, 18, 19, 20, 27, 46, 47, 54, 80, 239}
WRITABLE = {5, 6, 7, 21, 23, 30, 44}
REPLY_DELAY = 0.0005
TICK = 0.02                 # internal IMU tick (register reads, estimator input)
WNV_TIME, REBOOT_TIME = 0.5, 1.5
NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")

DEFAULTS = dict(seed=1, field=0.5, dip=60.0, hard_iron=None, soft_iron=None, noise=0.001,
                accel_noise=0.01, hand_accel=0.3, motion="hand", motion_start="reset",
                turn_rate=60.0, pauses=0, gyro_noise=0.003, gyro_bias=0.002, gyro_scale=0.0,
                gyro_sign=1, gyro_units="rad", jitter_ms=0.0, burst_ms=0.0, clock_error=0.0,
                estimator="magnetometer")


class DeviceError(Exception):
    def __init__(self, code):
        super().__init__(code)
        self.code = code


# ----------------------------------------------------------------------------- checksums
def checksum8(body: bytes) -> int:
    c = 0
    for b in body:
        c ^= b
    return c


def crc16(body: bytes) -> int:
    """CRC-16/XMODEM: poly 0x1021, init 0, no reflection, no final xor."""
    crc = 0
    for b in body:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def frame(body: str, mode: int = 1) -> bytes:
    """Frame a body (text between $ and *) with an 8-bit checksum (mode 1) or CRC16 (mode 3)."""
    raw = body.encode("ascii")
    ck = "%04X" % crc16(raw) if mode == 3 else "%02X" % checksum8(raw)
    return b"$" + raw + b"*" + ck.encode("ascii") + b"\r\n"


# ----------------------------------------------------------------------------- rotations
def rot(axis, ang):
    """Rotation matrix of angle ang (rad) about the given axis (Rodrigues)."""
    a = np.asarray(axis, float)
    n = np.linalg.norm(a)
    if n < 1e-15 or ang == 0:
        return np.eye(3)
    x, y, z = a / n
    K = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * K @ K


def rotvec(v):
    v = np.asarray(v, float)
    return rot(v, float(np.linalg.norm(v)))


def euler_to_R(yaw, pitch, roll):
    """Body->NED DCM, R = Rz(yaw) Ry(pitch) Rx(roll), radians."""
    cy, sy, cp, sp, cr, sr = (math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch),
                              math.cos(roll), math.sin(roll))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def R_to_euler(R):
    """(yaw, pitch, roll) in radians from a body->NED DCM."""
    return (math.atan2(R[1, 0], R[0, 0]), -math.asin(max(-1.0, min(1.0, R[2, 0]))),
            math.atan2(R[2, 1], R[2, 2]))


def R_to_quat(R):
    """Unit quaternion (w, x, y, z) of a rotation matrix, w >= 0."""
    w = math.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + R[0, 0] - R[1, 1] - R[2, 2])) / 2, R[2, 1] - R[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - R[0, 0] + R[1, 1] - R[2, 2])) / 2, R[0, 2] - R[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - R[0, 0] - R[1, 1] + R[2, 2])) / 2, R[1, 0] - R[0, 1])
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


def sines(t, f, a, p, deriv=False):
    """Sum over the last axis of a sin(2 pi f t + p) (or its time derivative); t scalar or (N,)."""
    t = np.asarray(t, float)[..., None, None] if np.ndim(t) else float(t)
    if deriv:
        return np.sum(a * 2 * np.pi * f * np.cos(2 * np.pi * f * t + p), axis=-1)
    return np.sum(a * np.sin(2 * np.pi * f * t + p), axis=-1)


# ----------------------------------------------------------------------------- motions
class HandAccel:
    """Linear acceleration (NED, m/s^2) of a hand: 12 seeded sinusoids per axis in 0.2-2 Hz."""

    def __init__(self, rng, rms, n=12):
        self.f = rng.uniform(0.2, 2.0, (3, n))
        self.p = rng.uniform(0, 2 * np.pi, (3, n))
        self.a = np.full((3, n), rms * math.sqrt(2.0 / n))

    def at(self, tau):
        return sines(tau, self.f, self.a, self.p)


class Motion:
    """state(tau) -> (R body->NED, body angular rate rad/s, linear acceleration NED m/s^2).
    tau is the motion time; for tau <= 0 the device sits still at its first pose."""

    def __init__(self, rng, opts):
        self.R0 = rot((0, 0, 1), rng.uniform(-np.pi, np.pi))
        self.rate = math.radians(opts["turn_rate"])
        self.acc = HandAccel(rng, opts["hand_accel"])

    def state(self, tau):
        if tau <= 0:
            return self.R0, np.zeros(3), np.zeros(3)
        return self._state(tau)

    def _state(self, tau):
        return self.R0, np.zeros(3), np.zeros(3)


class AxesMotion(Motion):
    """AN012: one revolution about body x, then y, then z, repeating; smooth rate profile."""

    def _state(self, tau):
        T = 2 * np.pi / self.rate
        k, s = divmod(tau, T)
        axis = np.eye(3)[int(k) % 3]
        ang = 2 * np.pi * (s / T - math.sin(2 * np.pi * s / T) / (2 * np.pi))
        dang = 2 * np.pi / T * (1 - math.cos(2 * np.pi * s / T))
        return self.R0 @ rot(axis, ang), axis * dang, self.acc.at(tau)


class CarMotion(Motion):
    """Any heading, slow turns both ways (mean yaw rate about turn_rate/6 plus a slow seeded
    drift of turn_rate/30 so every heading comes round), roll and pitch within 5 deg."""

    def __init__(self, rng, opts):
        super().__init__(rng, opts)
        self.yaw0 = R_to_euler(self.R0)[0]
        self.f = rng.uniform(0.005, 0.05, (3, 4))
        self.p = rng.uniform(0, 2 * np.pi, (3, 4))
        self.a = rng.uniform(0.5, 1.0, (3, 4))
        self.a[1:] *= math.radians(2.5) / self.a[1:].sum(axis=1, keepdims=True)
        t = np.arange(0, 2000, 0.5)
        yaw_rate = sines(t, self.f[:1], self.a[:1], self.p[:1], True)
        self.a[0] *= (self.rate / 6) / np.mean(np.abs(yaw_rate))
        self.drift = rng.choice((-1, 1)) * self.rate / 30

    def _state(self, tau):
        e = sines(tau, self.f, self.a, self.p) - np.sum(self.a * np.sin(self.p), axis=1)
        de = sines(tau, self.f, self.a, self.p, True)
        yaw, pitch, roll = self.yaw0 + e[0] + self.drift * tau, e[1], e[2]
        dy, dp, dr = de[0] + self.drift, de[1], de[2]
        cp, sp, cr, sr = math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
        w = np.array([dr - dy * sp, dp * cr + dy * cp * sr, -dp * sr + dy * cp * cr])
        return euler_to_R(yaw, pitch, roll), w, np.zeros(3)


class HandMotion(Motion):
    """Tumbling in the hands: body rate = seeded sinusoids (0.04-0.35 Hz) scaled to a mean
    turning rate of turn_rate, integrated on a 5 ms grid; optional ~1 s pauses every 10-20 s."""
    H = 0.005

    def __init__(self, rng, opts):
        super().__init__(rng, opts)
        self.f = rng.uniform(0.04, 0.35, (3, 5))
        self.p = rng.uniform(0, 2 * np.pi, (3, 5))
        self.a = rng.uniform(0.5, 1.0, (3, 5))
        t = np.arange(0, 600, 0.1)
        self.a *= self.rate / np.mean(np.linalg.norm(sines(t, self.f, self.a, self.p), axis=1))
        self.pauses = []
        if opts["pauses"]:
            p = 0.0
            for _ in range(3000):
                p += rng.uniform(10, 20)
                self.pauses.append(p)
                p += 1.6
        self.knots = [self.R0]                 # attitude every H seconds
        self.kbase = 0

    def envelope(self, tau):
        """1 while moving; ramps to 0 over 0.3 s, 1 s still, ramps back (pauses=1 only)."""
        i = bisect_right(self.pauses, tau) - 1
        if i < 0:
            return 1.0
        s = tau - self.pauses[i]
        if s < 0.3:
            return 0.5 * (1 + math.cos(math.pi * s / 0.3))
        if s < 1.3:
            return 0.0
        if s < 1.6:
            return 0.5 * (1 - math.cos(math.pi * (s - 1.3) / 0.3))
        return 1.0

    def omega(self, tau):
        return sines(tau, self.f, self.a, self.p) * self.envelope(tau)

    def _extend(self):
        k0 = self.kbase + len(self.knots) - 1
        mids = (k0 + np.arange(200) + 0.5) * self.H
        W = sines(mids, self.f, self.a, self.p) * self.H
        if self.pauses:
            W *= np.array([self.envelope(m) for m in mids])[:, None]
        R = self.knots[-1]
        for v in W:
            R = R @ rotvec(v)                  # body-frame rate: rotate on the right
            self.knots.append(R)
        if len(self.knots) > 8000:        # keep the last ~30 s of knots
            del self.knots[:2000]
            self.kbase += 2000

    def _state(self, tau):
        k = int(tau // self.H)
        if k < self.kbase:
            raise RuntimeError("hand motion queried too far in the past")
        while k + 1 >= self.kbase + len(self.knots):
            self._extend()
        dt = tau - k * self.H
        R = self.knots[k - self.kbase] @ rotvec(self.omega(k * self.H + dt / 2) * dt)
        return R, self.omega(tau), self.acc.at(tau) * self.envelope(tau)


MOTIONS = {"still": Motion, "axes": AxesMotion, "car": CarMotion, "hand": HandMotion}


# ----------------------------------------------------------------------------- on-board HSI
def fit_symmetric(X):
    """Algebraic ellipsoid fit: symmetric C (det 1) and centre B with |C (x - B)| = const."""
    mu = X.mean(axis=0)
    x, y, z = (X - mu).T
    D = np.column_stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, 2 * x, 2 * y, 2 * z])
    v = np.linalg.lstsq(D, np.ones(len(X)), rcond=None)[0]
    A = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
    try:
        c = -np.linalg.solve(A, v[6:9])
    except np.linalg.LinAlgError:
        return None
    M = A / (1 + c @ A @ c)
    w, V = np.linalg.eigh(M)
    if w.min() <= 0 or w.max() / w.min() > 4:
        return None
    C = V @ np.diag(np.sqrt(w)) @ V.T
    return C / np.cbrt(np.linalg.det(C)), c + mu


def align_to_vertical(U, Dn):
    """Rotation Q making the angle between Q u_i and the known down vector d_i constant."""
    Q = np.eye(3)
    for _ in range(3):
        V = U @ Q.T
        A = np.column_stack([np.cross(V, Dn), -np.ones(len(V))])
        s = np.linalg.svd(A[:, :3] / np.linalg.norm(V, axis=1).mean(), compute_uv=False)
        if s[-1] / math.sqrt(len(V)) < 0.1:
            return np.eye(3)
        sol = np.linalg.lstsq(A, -np.einsum("ij,ij->i", Dn, V), rcond=None)[0]
        Q = rotvec(sol[:3]) @ Q
    return Q


class HsiEstimator:
    """Own design of register 47: samples of the field after register 23 (decimated by change of
    direction) go into 8 octant bins of bounded size; once a second, if the data spread in all
    three directions, an ellipsoid fit is made and register 47 is blended toward it with a
    time constant set by ConvergeRate. 'gravity' also rotates C to keep the dip angle constant."""
    TAU = {1: 18.0, 2: 13.0, 3: 9.0, 4: 6.5, 5: 4.5}
    KEEP = {1: 150, 2: 120, 3: 90, 4: 70, 5: 50}

    def __init__(self, gravity):
        self.gravity = gravity
        self.reset()

    def reset(self):
        self.C, self.B = np.eye(3), np.zeros(3)
        self.bins = [deque() for _ in range(8)]
        self.last, self.count, self.last_bin, self.resid = None, 0, 0, 0.0

    def add(self, x, down, rate):
        if self.last is not None and np.linalg.norm(x - self.last) < 0.02 * np.linalg.norm(x):
            return
        self.last = x
        d = x - self.B
        b = int(d[0] < 0) + 2 * int(d[1] < 0) + 4 * int(d[2] < 0)
        self.bins[b].append((x, down))
        while len(self.bins[b]) > self.KEEP[rate]:
            self.bins[b].popleft()
        self.count, self.last_bin = self.count + 1, b

    def update(self, rate):
        data = [s for dq in self.bins for s in dq]
        if len(data) < 60:
            return
        X = np.array([s[0] for s in data])
        w = np.linalg.eigvalsh(np.cov(X.T))
        if w[0] < 0.1 * w[2]:
            return                              # not enough spread: keep the current solution
        fit = fit_symmetric(X)
        if fit is None:
            return
        C, B = fit
        if self.gravity:
            C = align_to_vertical((X - B) @ C.T, np.array([s[1] for s in data])) @ C
        a = 1 - math.exp(-1.0 / self.TAU[rate])
        self.C = (self.C + a * (C - self.C)).astype(np.float32).astype(float)
        self.B = (self.B + a * (B - self.B)).astype(np.float32).astype(float)
        r = np.linalg.norm((X - self.B) @ self.C.T, axis=1)
        self.resid = float(np.mean(np.abs(r - r.mean())))


# ----------------------------------------------------------------------------- the device
def factory_registers():
    return dict(baud=[115200, 115200], ador=[14, 14], rate=[40, 40],
                ref=[1.0, 0.0, 1.8, 0.0, 0.0, -9.793746], C23=np.eye(3), B23=np.zeros(3),
                comm=[0, 0, 0, 0, 1, 0, 1], hsi=[1, 3, 5])


def f32(v):
    """A stored float32 value printed in the shortest fixed-point form (1 -> '1')."""
    s = np.format_float_positional(np.float32(v), trim="-")
    return "0" if s in ("-0", "0") else s


def fmt(vals, spec):
    return ",".join(format(float(v), spec) for v in vals)


class IndependentVN100:
    host_baud = None
    closed = False

    def __init__(self, options=None):
        opts = dict(DEFAULTS)
        for k, v in (options or {}).items():
            if k not in DEFAULTS:
                raise ValueError("unknown option %r" % k)
            opts[k] = v
        self._check_options(opts)
        self.opts = opts
        seed = int(opts["seed"])
        rng = [np.random.default_rng([seed, i]) for i in range(8)]
        self._rng_async, self._rng_imu, self._rng_jit = rng[3], rng[4], rng[5]
        # iron: hard iron up to 0.3 G per axis; soft iron = small rotation x symmetric stretch
        H = opts["hard_iron"]
        self.H = np.array(H, float) if H is not None else rng[0].uniform(-0.3, 0.3, 3)
        if opts["soft_iron"] is not None:
            self.S = np.array(opts["soft_iron"], float).reshape(3, 3)
        else:
            V = rotvec(rng[0].normal(size=3) * 2.0)
            stretch = V @ np.diag(1 + rng[0].uniform(-0.15, 0.15, 3)) @ V.T
            self.S = rot(rng[0].normal(size=3), math.radians(rng[0].uniform(0, 3))) @ stretch
        dip = math.radians(opts["dip"])
        self.f_ned = opts["field"] * np.array([math.cos(dip), 0.0, math.sin(dip)])
        self.motion = MOTIONS[opts["motion"]](rng[1], opts)
        b = rng[2].normal(size=3)
        self.gyro_bias = opts["gyro_bias"] * b / np.linalg.norm(b)
        self.att_offset = rng[2].normal(0, math.radians(0.1), 3)
        ms = opts["motion_start"]
        self._t_start = None if ms == "reset" else float(ms)
        self.est = HsiEstimator(opts["estimator"] == "gravity")
        self.reg = factory_registers()
        self.flash = copy.deepcopy(self.reg)
        self._t = 0.0
        self._queue, self._seq = [], 0
        self._rx, self._pending = None, deque()
        self._busy_until, self._boot_until = -1.0, -1.0
        self._paused, self._kmd = False, False
        self._tick_n, self._tick_t, self._latest = 0, 0.0, None
        self._restart_async(0.0)
        self._advance(0.0)

    @staticmethod
    def _check_options(o):
        ms, si = o["motion_start"], o["soft_iron"]
        ok = dict(motion=o["motion"] in MOTIONS, gyro_sign=o["gyro_sign"] in (1, -1),
                  estimator=o["estimator"] in ("magnetometer", "gravity"),
                  gyro_units=o["gyro_units"] in ("rad", "deg"),
                  motion_start=ms == "reset" or (isinstance(ms, (int, float)) and ms >= 0),
                  hard_iron=o["hard_iron"] is None or len(o["hard_iron"]) == 3,
                  soft_iron=si is None or (len(si) == 9 and abs(np.linalg.det(
                      np.reshape(np.array(si, float), (3, 3)))) > 1e-9),
                  turn_rate=0 < o["turn_rate"] <= 1000, field=o["field"] > 0,
                  clock_error=o["clock_error"] > -0.5)
        for k in ("noise", "accel_noise", "hand_accel", "gyro_noise", "gyro_bias", "jitter_ms",
                  "burst_ms"):
            ok[k] = o[k] >= 0
        bad = [k for k, good in ok.items() if not good]
        if bad:
            raise ValueError("bad option value(s): " + ", ".join(bad))

    # ------------------------------------------------------------------ physics
    def _measure(self, t, rng):
        """One noisy sample of every sensor at simulated time t."""
        o = self.opts
        tau = -1.0 if self._t_start is None else t - self._t_start
        R, w, a_lin = self.motion.state(tau)
        raw = self.S @ (R.T @ self.f_ned) + self.H + rng.normal(0, o["noise"], 3)
        acc = R.T @ (a_lin - np.array([0, 0, G])) + rng.normal(0, o["accel_noise"], 3)
        gyr = (1 + o["gyro_scale"]) * w + self.gyro_bias + rng.normal(0, o["gyro_noise"], 3)
        gyr = o["gyro_sign"] * gyr * (180 / math.pi if o["gyro_units"] == "deg" else 1.0)
        ypr = np.array(R_to_euler(R)) + self.att_offset + rng.normal(0, math.radians(0.03), 3)
        return dict(t=t, R=R, omega=w, a_lin=a_lin, raw=raw, acc=acc, gyr=gyr, ypr=ypr)

    def _after23(self, raw):
        return self.reg["C23"] @ (raw - self.reg["B23"])

    def _mag_out(self, raw):
        m = self._after23(raw)
        return self.est.C @ (m - self.est.B) if self.reg["hsi"][1] == 3 else m

    def _tick(self, t):
        m = self._latest = self._measure(t, self._rng_imu)
        self._tick_n += 1
        if t >= self._boot_until and self.reg["hsi"][0] == 1 and not self._kmd:
            if self._tick_n % 2 == 0:                 # estimator input at 25 Hz
                self.est.add(self._after23(m["raw"]), m["R"][2], self.reg["hsi"][2])
            if self._tick_n % 50 == 0:                # a fit once a second
                self.est.update(self.reg["hsi"][2])

    # ------------------------------------------------------------------ time keeping
    def _restart_async(self, anchor):
        self._asy_anchor, self._asy_k = anchor, 0
        self._asy_period = 1.0 / (self.reg["rate"][0] * (1 + self.opts["clock_error"]))
        self._asy_t = -1.0
        self._schedule_async()

    def _schedule_async(self):
        self._asy_k += 1
        t = self._asy_anchor + self._asy_k * self._asy_period
        if self.opts["jitter_ms"] > 0:
            t += self._rng_jit.normal(0, self.opts["jitter_ms"] / 1000)
        self._asy_t = max(t, self._asy_t + 1e-6)

    def _async_on(self):
        return self.reg["ador"][0] != 0 and not self._paused

    def _advance(self, t):
        """Run every internal event up to time t, in time order."""
        while True:
            ev = []
            if self._pending and self._busy_until <= t:
                ev.append((max(self._busy_until, self._pending[0][1]), 0))
            if self._tick_t <= t:
                ev.append((self._tick_t, 1))
            if self._asy_t <= t:
                ev.append((self._asy_t, 2))
            if not ev:
                break
            te, kind = min(ev)
            if kind == 0:
                line, _ = self._pending.popleft()
                self._execute(line, te)
            elif kind == 1:
                self._tick(te)
                self._tick_t = (self._tick_n) * TICK
            else:
                if self._async_on() and te >= self._boot_until:
                    self._send(self._async_line(self._measure(te, self._rng_async)), te)
                self._schedule_async()
        self._t = max(self._t, t)

    def _release(self, t):
        b = self.opts["burst_ms"] / 1000
        if b <= 0:
            return t
        k = round(t / b)
        return k * b if k * b >= t else (k + 1) * b

    def _send(self, body, t):
        mode = self.reg["comm"][4]
        heapq.heappush(self._queue, (self._release(t), self._seq, frame(body, mode),
                                     self.reg["baud"][0]))
        self._seq += 1

    # ------------------------------------------------------------------ engine interface
    def receive(self, data: bytes, now: float) -> None:
        now = max(float(now), self._t)
        self._advance(now)
        if self.host_baud is not None and self.host_baud != self.reg["baud"][0]:
            return                                    # framing garbage at the wrong baud
        if now < self._boot_until:
            return
        for b in bytes(data):
            if b == 0x24:
                self._rx = bytearray(b"$")
            elif self._rx is None:
                continue
            elif b in (0x0D, 0x0A):
                line, self._rx = bytes(self._rx), None
                if self._busy_until > now:
                    self._pending.append((line, now))
                else:
                    self._execute(line, now)
            elif b < 0x20 or b > 0x7E:
                self._rx = None
            elif len(self._rx) >= 256:
                self._rx = None
                self._error(2, now)
            else:
                self._rx.append(b)

    def output(self, now: float) -> bytes:
        self._advance(max(float(now), self._t))
        out = []
        while self._queue and self._queue[0][0] <= now + 1e-12:
            _, _, data, baud = heapq.heappop(self._queue)
            if self.host_baud is not None and self.host_baud != baud:
                data = bytes(c | 0x80 for c in data)
            out.append(data)
        return b"".join(out)

    def next_event(self) -> float:
        c = [self._queue[0][0]] if self._queue else []
        if self._pending:
            c.append(self._release(max(self._busy_until, self._t) + REPLY_DELAY))
        if self._async_on():
            c.append(self._release(max(self._asy_t, self._boot_until)))
        return min(c) if c else math.inf

    # ------------------------------------------------------------------ commands
    def _error(self, code, t):
        mode = self.reg["comm"][6]
        if mode == 0:
            return
        self._send("VNERR,%02d" % code, t + REPLY_DELAY)
        if mode == 2:
            self.reg["ador"][0] = 0

    def _execute(self, line, now):
        try:
            self._command(line.decode("ascii"), now)
        except DeviceError as e:
            self._error(e.code, now)

    def _command(self, text, now):
        star = text.rfind("*")
        if star < 0:
            raise DeviceError(3)
        body, ck = text[1:star], text[star + 1:]
        raw, ck = body.encode("ascii"), ck.upper()
        want = {2: lambda: "%02X" % checksum8(raw), 4: lambda: "%04X" % crc16(raw)}
        if ck not in ("XX", "XXXX") and (len(ck) not in want or ck != want[len(ck)]()):
            raise DeviceError(3)
        fields = body.split(",")
        head, args = fields[0], fields[1:]
        t = now + REPLY_DELAY
        if head == "VNRRG":
            rid = self._reg_id(args)
            self._send("VNRRG,%02d,%s" % (rid, self._read(rid, args[1:])), t)
        elif head == "VNWRG":
            rid = self._reg_id(args)
            self._write(rid, args[1:], now)
        elif head in ("VNWNV", "VNRFS", "VNRST", "VNTAR"):
            if args:
                raise DeviceError(6)
            if head == "VNWNV":
                self.flash = copy.deepcopy(self.reg)
                self._busy_until = now + WNV_TIME
                self._send("VNWNV", self._busy_until)
            else:
                self._send(head, t)
                if head == "VNRFS":
                    self.flash = factory_registers()
                if head != "VNTAR":
                    self._reboot(t)
        elif head in ("VNASY", "VNKMD"):
            if len(args) != 1:
                raise DeviceError(5 if not args else 6)
            on = self._int(args[0], (0, 1))
            if head == "VNASY":
                self._paused = not on
            else:
                self._kmd = bool(on)
            self._send("%s,%d" % (head, on), t)
        else:
            raise DeviceError(4)

    def _reboot(self, t):
        self._boot_until = t + REBOOT_TIME
        self.reg = copy.deepcopy(self.flash)
        self.est.reset()
        self._paused = self._kmd = False
        self._rx, self._pending = None, deque()
        self._restart_async(self._boot_until)

    @staticmethod
    def _int(s, allowed=None):
        if not NUMBER.match(s.strip()):
            raise DeviceError(7)
        v = float(s)
        if v != int(v) or (allowed is not None and int(v) not in allowed):
            raise DeviceError(7)
        return int(v)

    @staticmethod
    def _floats(args, n):
        if len(args) < n:
            raise DeviceError(5)
        if len(args) > n:
            raise DeviceError(6)
        out = []
        for s in args:
            if not NUMBER.match(s.strip()):
                raise DeviceError(7)
            out.append(float(np.float32(float(s))))
        return out

    def _reg_id(self, args):
        if not args:
            raise DeviceError(5)
        rid = self._int(args[0])
        if rid not in READ_ONLY | WRITABLE:
            raise DeviceError(8)
        return rid

    def _port(self, rid, extra):
        """Registers 5-7 take an optional serial port field (1 or 2)."""
        if rid not in (5, 6, 7) and extra:
            raise DeviceError(6)
        if len(extra) > 1:
            raise DeviceError(6)
        return self._int(extra[0], (1, 2)) if extra else None

    def _line_length(self, ador):
        return len(frame(self._async_body(ador, self._latest), self.reg["comm"][4]))

    def _write(self, rid, args, now):
        if rid in READ_ONLY:
            raise DeviceError(9)
        r = self.reg
        if rid in (5, 6, 7):
            if not args:
                raise DeviceError(5)
            port = self._port(rid, args[1:])
            p = (port or 1) - 1
            key = {5: "baud", 6: "ador", 7: "rate"}[rid]
            allowed = {5: BAUDS, 6: (0,) + tuple(HEADERS), 7: RATES}[rid]
            v = self._int(args[0], allowed)
            ador = v if rid == 6 else r["ador"][p]
            rate = v if rid == 7 else r["rate"][p]
            if rid != 5 and ador and 10 * self._line_length(ador) * rate > r["baud"][p]:
                raise DeviceError(12)
            reply = "VNWRG,%02d,%d" % (rid, v) + (",%d" % port if port else "")
            self._send(reply, now + REPLY_DELAY)      # sent before the change (baud)
            r[key][p] = v
            if rid == 7 and p == 0:
                self._restart_async(now)
            return
        if rid == 21:
            r["ref"] = self._floats(args, 6)
        elif rid == 23:
            v = self._floats(args, 12)
            C = np.array(v[:9]).reshape(3, 3)
            r["C23"], r["B23"] = C, np.array(v[9:])
        elif rid == 30:
            self._floats(args, 7)                     # count and number checks
            v = [self._int(s) for s in args]
            limits = [(0, 1, 2, 3), (0, 1), (0, 1, 2, 3), (0, 1), (1, 3), (0, 1, 3), (0, 1, 2)]
            if any(x not in lim for x, lim in zip(v, limits)):
                raise DeviceError(7)
            self._send("VNWRG,30," + ",".join(map(str, v)), now + REPLY_DELAY)
            r["comm"] = v                             # reply framed with the old setting
            return
        elif rid == 44:
            if len(args) != 3:
                raise DeviceError(5 if len(args) < 3 else 6)
            mode = self._int(args[0], (0, 1, 2))
            out = self._int(args[1], (1, 3))
            rate = self._int(args[2], (1, 2, 3, 4, 5))
            if mode == 2:
                self.est.reset()
                mode = 1
                if self._t_start is None:
                    self._t_start = now               # the person starts turning when told
            r["hsi"] = [mode, out, rate]
        self._send("VNWRG,%02d,%s" % (rid, self._read(rid, [])), now + REPLY_DELAY)

    # ------------------------------------------------------------------ registers
    def _read(self, rid, extra):
        r, m = self.reg, self._latest
        port = self._port(rid, extra)
        if rid in (5, 6, 7):
            key = {5: "baud", 6: "ador", 7: "rate"}[rid]
            v = r[key][(port or 1) - 1]
            return "%d" % v + (",%d" % port if port else "")
        mag = fmt(self._mag_out(m["raw"]), "+.4f")
        acc, gyr = fmt(m["acc"], "+.3f"), fmt(m["gyr"], "+.6f")
        ypr, quat = fmt(np.degrees(m["ypr"]), "+.3f"), self._quat(m, "+.6f")
        temp_pres = "+25.0,+101.325"
        table = {
            1: lambda: "VN-100T-CR", 2: lambda: "2", 3: lambda: "0100015800",
            4: lambda: "2.1.0.0", 8: lambda: ypr, 9: lambda: quat,
            15: lambda: ",".join([quat, mag, acc, gyr]), 17: lambda: mag, 18: lambda: acc,
            19: lambda: gyr, 20: lambda: ",".join([mag, acc, gyr]),
            21: lambda: ",".join(f32(v) for v in r["ref"]),
            23: lambda: ",".join(f32(v) for v in list(r["C23"].ravel()) + list(r["B23"])),
            27: lambda: ",".join([ypr, mag, acc, gyr]),
            30: lambda: ",".join(map(str, r["comm"])),
            44: lambda: ",".join(map(str, r["hsi"])),
            46: self._read46,
            47: lambda: ",".join(f32(v) for v in list(self.est.C.ravel()) + list(self.est.B)),
            54: lambda: ",".join([fmt(m["raw"], "+.4f"), acc, gyr, temp_pres]),
            80: lambda: ",".join([f32(TICK), fmt(np.degrees(m["omega"]) * TICK, "+.6f"),
                                  fmt(m["acc"] * TICK, "+.6f")]),     # over the last tick
            239: lambda: ",".join([ypr, fmt(m["R"].T @ m["a_lin"], "+.3f"), gyr]),
        }
        return table[rid]()

    def _read46(self):
        """LastBin, NumMeas, AvgResidual, LastMeas xyz, Bin0..7 (fill of the estimator's bins)."""
        e, last = self.est, self._after23(self._latest["raw"])
        return ",".join(["%d" % e.last_bin, "%d" % e.count, f32(e.resid)] + [f32(v) for v in last]
                        + ["%d" % min(255, len(b)) for b in e.bins])

    @staticmethod
    def _quat(m, spec):
        R = euler_to_R(*m["ypr"])
        w, x, y, z = R_to_quat(R)
        return fmt((x, y, z, w), spec)                 # scalar last

    def _async_body(self, ador, m):
        ypr = fmt(np.degrees(m["ypr"]), "+08.3f")
        mag = fmt(self._mag_out(m["raw"]), "+08.4f")
        acc, gyr = fmt(m["acc"], "+07.3f"), fmt(m["gyr"], "+010.6f")
        parts = {1: [ypr], 8: [self._quat(m, "+09.6f"), mag, acc, gyr],
                 10: [fmt(self._mag_out(m["raw"]), "+.4f")], 11: [acc], 12: [gyr],
                 13: [mag, acc, gyr], 14: [ypr, mag, acc, gyr],
                 19: [fmt(m["raw"], "+08.4f"), acc, gyr, "+25.0", "+101.325"]}[ador]
        c = self.reg["comm"]
        if c[0]:
            parts.append("T%d" % (self._tick_n if c[0] == 3 else 0))
        if c[1]:
            parts.append("S0000")
        return HEADERS[ador] + "," + ",".join(parts)

    def _async_line(self, m):
        return self._async_body(self.reg["ador"][0], m)

    # ------------------------------------------------------------------ truth
    def effective(self):
        """Raw-frame (C, B) the output applies now (registers 23, 44 and 47 combined)."""
        C23, B23 = self.reg["C23"], self.reg["B23"]
        if self.reg["hsi"][1] != 3:
            return C23.copy(), B23.copy()
        return self.est.C @ C23, B23 + np.linalg.solve(C23, self.est.B)

    def heading_errors(self, C, B):
        """(worst, rms) heading error in degrees of the raw-frame compensation (C, B)."""
        return self._heading_stats(C, B)[:2]

    def _heading_stats(self, C, B):
        if not hasattr(self, "_grid"):
            g = np.random.default_rng(20240601)
            n = 4000
            yaw, roll = g.uniform(-np.pi, np.pi, n), g.uniform(-np.pi, np.pi, n)
            pitch = g.uniform(-math.radians(80), math.radians(80), n)
            Rs = np.array([euler_to_R(*a) for a in zip(yaw, pitch, roll)])
            self._grid = (yaw, Rs)
        yaw, Rs = self._grid
        raw = np.einsum("ij,njk,k->ni", self.S, Rs.transpose(0, 2, 1), self.f_ned) + self.H
        mc = (raw - np.asarray(B, float)) @ np.asarray(C, float).T
        w = np.einsum("nij,nj->ni", Rs, mc)            # estimated field in NED
        vx = np.cos(yaw) * w[:, 0] + np.sin(yaw) * w[:, 1]
        vy = -np.sin(yaw) * w[:, 0] + np.cos(yaw) * w[:, 1]
        err = np.degrees(np.angle(np.exp(1j * (np.arctan2(-vy, vx) - yaw))))
        norm = np.linalg.norm(mc, axis=1)
        half = 100 * (norm.max() - norm.min()) / 2 / norm.mean()
        return float(np.abs(err).max()), float(np.sqrt(np.mean(err ** 2))), float(half)

    def truth(self) -> dict:
        C, B = self.effective()
        worst, rms, half = self._heading_stats(C, B)
        Ct = np.linalg.inv(self.S)
        return dict(true_solution=dict(C=Ct.tolist(), B=self.H.tolist()),
                    effective=dict(C=C.tolist(), B=B.tolist()),
                    heading_error_worst_deg=worst, heading_error_rms_deg=rms,
                    norm_half_range_pct=half, heading_errors=self.heading_errors,
                    register47=dict(C=self.est.C.tolist(), B=self.est.B.tolist()),
                    hard_iron=self.H.tolist(), soft_iron=self.S.ravel().tolist(),
                    time=self._t, motion_started=self._t_start,
                    attitude=self._latest["R"].tolist())
