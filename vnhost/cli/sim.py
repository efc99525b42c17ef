"""``vnhost sim``: a simulated VN-100 on a new pseudo-terminal, for trying vnhost (or anything) without hardware.

Its options are the simulator's own table (``sim.options.OPTIONS``, shared with the ``vnsim://``
URL), so a new simulator option appears here without a line of CLI; the serving is the
simulator's (``sim.serve``, imported when the command runs: the simulated device needs numpy).
"""

import signal
import sys
import threading

import click

from ..sim.options import OPTIONS
from .options import OutputFile, exits

HELP = "Serve a simulated VN-100 on a new pseudo-terminal; print its path first, alone on a line."


def _default_text(value):
    """An option's default as it is typed (``0,0,0``, ``off``, ``none``), not as Python prints it."""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, (tuple, list)):
        return ",".join("{:g}".format(v) for v in value)
    if isinstance(value, float):
        return "{:g}".format(value)
    return "none" if value is None else str(value)


def _sim_options(func):
    for option in reversed(OPTIONS):
        choices = getattr(option.parse, "choices", None)
        text = option.help
        if option.name == "speed":  # a pty runs in real time: virtual time works in-process only
            text = "simulated seconds per wall second, a positive number (max, virtual time, works " \
                   "in-process only: vnsim://?speed=max)"
        func = click.option("--" + option.name.replace("_", "-"), option.name, default=None,
                            metavar="|".join(choices) if choices else "VALUE",
                            help="{} (default: {}).".format(text, _default_text(option.default)))(func)
    return func


@exits(78, e0="stopped by SIGINT or SIGTERM, or the simulated device unplugged (close_at)",
       e78="an unknown or bad option (speed max: in-process only)",
       e130="interrupted before serving", e143="interrupted before serving")
@click.command("sim", help=HELP + """

    Times in options are simulated seconds from the start. The simulator serves until SIGINT or
    SIGTERM (exit 0), or until the simulated device is unplugged (close_at). SIGUSR1 cuts the simulated
    device's power: it reboots with what flash holds (WNV's values, or the factory's).""")
@_sim_options
@click.option("--truth-out", type=OutputFile(), default=None,
              help="When stopping, write the true parameters and remaining error here (JSON).")
@click.option("--hold-after", default=None, metavar="COMMAND[#N]",
              help="After the N-th (1st) command line starting with COMMAND (VNWRG,23 or VNWNV) is answered, "
                   "take no input until SIGUSR2 (for fault tests).")
@click.option("--events", is_flag=True,
              help="Print on stdout, after the path, 'held LINE', 'wnv' for each WNV received and 'power cycled' "
                   "(for fault tests).")
@click.option("--link", default=None, metavar="PATH",
              help="Serve through a symlink PATH naming the pty (printed instead of it), as /dev/serial/by-id names "
                   "an adapter: a re-plugged device comes back on a new pty under it.")
@click.option("--control", is_flag=True,
              help="Take fault lines on stdin while serving: 'fault NAME [VALUE]', 'heal', 'power', 'release', each "
                   "answered on stdout (for fault tests; see vnhost.sim.control).")
def sim(truth_out, hold_after, events, link, control, **options):
    from ..sim.serve import serve
    stop, power, release, lines = [], [], [], []

    def ready(path):
        signal.signal(signal.SIGINT, lambda *_: stop.append(1))
        signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
        signal.signal(signal.SIGUSR1, lambda *_: power.append(1))
        signal.signal(signal.SIGUSR2, lambda *_: release.append(1))
        click.echo(path)
        sys.stdout.flush()
        if control:
            threading.Thread(target=lambda: [lines.append(line) for line in sys.stdin], daemon=True).start()

    def say(text):
        if events:
            click.echo(text)
            sys.stdout.flush()

    def controls(engine):
        def held(text):
            say("held " + text)
        engine.on_wnv = lambda: say("wnv")
        if hold_after:
            prefix, _, count = hold_after.partition("#")
            if count and not count.isdigit():
                raise click.BadParameter("COMMAND[#N], N a count: not {!r}".format(hold_after), param_hint="--hold-after")
            engine.hold_after, engine.on_hold = (prefix, int(count or 1)), held
        engines.append(engine)

    engines = []

    def stopped():
        # the signals' work is done here, between two turns of the serving loop, never inside one
        for engine in engines:
            if power:
                del power[:]
                engine.power_cycle(engine.last_time)
                say("power cycled")
            if release:
                del release[:]
                engine.release()
            while lines:
                from ..sim.control import carry_out
                answer = carry_out(engine, lines.pop(0), engine.last_time)
                if answer:
                    click.echo(answer)
                    sys.stdout.flush()
        return bool(stop)

    serve({k: v for k, v in options.items() if v is not None}, ready, stopped, truth_out, on_engine=controls,
          link=link)
