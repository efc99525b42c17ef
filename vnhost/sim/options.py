"""The simulator's options: one table for the ``vnsim://`` URL query and the ``vnhost sim`` flags.

``vnsim://?profile=fw3&seed=2`` and ``vnhost sim --profile fw3 --seed 2`` mean the same thing; an
option ``corrupt_rate`` in the URL is ``--corrupt-rate`` on the command line. Unknown options and bad
values raise ConfigError with the list of what is accepted.
"""

from collections import namedtuple
from urllib.parse import parse_qsl, urlsplit

from ..errors import ConfigError
from .profiles import PROFILES

Option = namedtuple("Option", "name parse default help")


def _choice(*names):
    def parse(text):
        if text not in names:
            raise ValueError("one of " + ", ".join(names))
        return text
    parse.choices = names
    return parse


def _speed(text):
    if str(text).lower() in ("max", "virtual", "inf"):
        return "max"
    value = float(text)
    if not value > 0:
        raise ValueError("a positive number, or max")
    return value


def _flag(text):
    lowered = str(text).lower()
    if lowered in ("1", "true", "yes", "on"):
        return True
    if lowered in ("0", "false", "no", "off"):
        return False
    raise ValueError("0 or 1")


def _fraction(text):
    value = float(text)
    if not 0.0 <= value <= 1.0:
        raise ValueError("a fraction between 0 and 1")
    return value


OPTIONS = (
    Option("profile", _choice(*sorted(PROFILES)), "fw2", "firmware profile"),
    Option("seed", int, 1, "random seed: the same seed and input give the same bytes"),
    Option("speed", _speed, 1.0, "simulated seconds per wall second, or max (virtual time)"),
    Option("number_format", _choice("profile", "fixed", "exp", "short"), "profile",
           "how register replies print floats"),
    Option("pad_ids", _flag, True, "pad register ids in replies to two digits"),
    Option("error_format", _choice("profile", "dec", "hex"), "profile", "error codes in $VNERR"),
    Option("line_ending", _choice("crlf", "lf", "cr"), "crlf", "what ends each line sent"),
)

BY_NAME = {o.name: o for o in OPTIONS}


def parse_value(name, text):
    option = BY_NAME.get(name)
    if option is None:
        raise ConfigError("unknown simulator option {!r} (known: {})".format(
            name, ", ".join(sorted(BY_NAME))))
    try:
        return option.parse(text)
    except (TypeError, ValueError) as exc:
        raise ConfigError("bad value {!r} for simulator option {}: {}".format(text, name, exc)) from None


def defaults():
    return {o.name: o.default for o in OPTIONS}


def from_mapping(values):
    """Options from a mapping of name -> text or value; missing ones take their defaults."""
    out = defaults()
    for name, value in values.items():
        out[name] = parse_value(name, value) if isinstance(value, str) else _checked(name, value)
    return out


def _checked(name, value):
    return parse_value(name, str(value) if not isinstance(value, bool) else str(int(value)))


def from_url(url):
    """Options from ``vnsim://[?name=value&...]``."""
    parts = urlsplit(url)
    if parts.scheme.lower() != "vnsim":
        raise ConfigError("not a vnsim URL: {!r}".format(url))
    if parts.netloc or parts.path.strip("/"):
        raise ConfigError("vnsim URL takes options in its query only, as vnsim://?profile=fw2: {!r}"
                          .format(url))
    pairs = parse_qsl(parts.query, keep_blank_values=True, strict_parsing=False)
    seen = {}
    for name, value in pairs:
        if name in seen:
            raise ConfigError("simulator option {} given twice".format(name))
        seen[name] = value
    return from_mapping(seen)
