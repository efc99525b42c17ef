"""The ``vnhost`` command as a subprocess: output, exit codes, and the simulator on a real pty."""

import json
import os
import signal
import subprocess
import sys

import pytest

from fakes import FakeVN100, serve_on_pty

FAST = "vnsim://?speed=max"


def vnhost(*args, env=None, timeout=60):
    full_env = {k: v for k, v in os.environ.items() if (not k.startswith("VNHOST_") or k == "VNHOST_LOCK_DIR")}
    full_env.update(env or {})
    return subprocess.run([sys.executable, "-m", "vnhost"] + list(args), capture_output=True, text=True,
                          timeout=timeout, env=full_env)


class SimProcess:
    """``vnhost sim`` in a subprocess; its first stdout line is the pty path."""

    def __init__(self, *args):
        self.proc = subprocess.Popen([sys.executable, "-m", "vnhost", "sim"] + list(args),
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.path = self.proc.stdout.readline().strip()

    def __enter__(self):
        assert self.path.startswith("/dev/"), self.proc.stderr.read() if self.proc.poll() is not None else ""
        return self

    def __exit__(self, *exc):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        self.proc.wait(timeout=10)


def test_version_and_module_entry():
    result = vnhost("--version")
    assert result.returncode == 0 and "vnhost" in result.stdout


def in_fresh_python(code):
    """Run ``code`` in a new interpreter (nothing imported yet) after ``import sys; from vnhost import cli``."""
    result = subprocess.run([sys.executable, "-c", "import sys\nfrom vnhost import cli\n" + code],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr


def test_help_does_not_import_numpy():
    in_fresh_python(
        "commands = [[name] for name in cli.COMMANDS] + [['register', 'read'], ['register', 'write']]\n"
        "assert len(commands) > 10\n"
        "for args in [['--help']] + [c + ['--help'] for c in commands] + [['history', '--state-dir', '/nonexistent']]:\n"
        "    assert cli.main(args) == 0, args\n"
        "    assert 'numpy' not in sys.modules, 'numpy imported by vnhost %s' % ' '.join(args)\n")


def test_the_group_help_loads_no_command_family_and_shows_each_commands_own_help():
    in_fresh_python(
        "assert cli.main(['--help']) == 0\n"
        "loaded = {m for m in sys.modules if m.startswith('vnhost.cli.') and m != 'vnhost.cli.lazy'}\n"
        "assert not loaded and 'vnhost.device' not in sys.modules and 'serial' not in sys.modules, loaded\n")
    import click
    from vnhost.cli import COMMANDS, cli
    ctx = click.Context(cli)
    for name, (_, short) in COMMANDS.items():
        assert cli.get_command(ctx, name).get_short_help_str(limit=1000) == short, name


def test_a_command_loads_its_own_family_only():
    in_fresh_python(
        "assert cli.main(['info', '--help']) == 0\n"
        "loaded = {m for m in sys.modules if m.startswith('vnhost.cli.')}\n"
        "assert 'vnhost.cli.device' in loaded, loaded\n"
        "assert not {'vnhost.cli.calibrate', 'vnhost.cli.solve', 'vnhost.cli.health', 'vnhost.cli.sim'} & loaded, loaded\n")


@pytest.mark.parametrize("profile", ["fw1", "fw2", "fw3"])
def test_info_json_in_process(profile):
    result = vnhost("info", "--port", FAST + "&profile=" + profile, "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert set(data) == {"model", "hardware_revision", "serial_number", "firmware", "baud", "async_type",
                         "async_rate", "mag_compensation", "mag_cal_control", "calculated_mag_cal"}
    for key in ("serial_number", "hardware_revision", "baud", "async_type", "async_rate"):
        assert isinstance(data[key], int)
    assert data["mag_compensation"]["C"] == [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
    assert len(data["calculated_mag_cal"]["B"]) == 3
    assert set(data["mag_cal_control"]) == {"hsi_mode", "hsi_output", "converge_rate"}


@pytest.mark.parametrize("profile,firmware", [("fw1", "1.1.140.0"), ("fw2", "2.1.0.0"), ("fw3", "3.1.0.0")])
def test_info_over_the_pty_of_vnhost_sim(profile, firmware):
    with SimProcess("--profile", profile) as sim:
        result = vnhost("info", "--port", sim.path, "--json")
        assert result.returncode == 0, result.stderr
        assert json.loads(result.stdout)["firmware"] == firmware
        human = vnhost("info", "--port", sim.path)
        assert "register 47" in human.stdout and human.stderr == ""


def test_sim_prints_its_path_first_and_stops_cleanly_on_sigint():
    sim = SimProcess("--profile", "fw3", "--seed", "2")
    with sim:
        assert os.path.exists(sim.path)
        sim.proc.send_signal(signal.SIGINT)
        assert sim.proc.wait(timeout=10) == 0


def test_register_write_takes_negative_values():
    with SimProcess() as sim:
        result = vnhost("register", "write", "23", "1", "0", "0", "0", "1", "0", "0", "0", "1", "-0.01",
                        "0", "0", "--port", sim.path, "--json")
        assert result.returncode == 0, result.stderr
        assert json.loads(result.stdout)["values"]["B"] == [-0.01, 0.0, 0.0]
        result = vnhost("register", "read", "23", "--json", env={"VNHOST_PORT": sim.path})
        assert json.loads(result.stdout)["values"]["B"][0] == pytest.approx(-0.01)


def test_stream_prints_parsed_lines():
    result = vnhost("stream", "--port", FAST, "--seconds", "0.5", "--json")
    assert result.returncode == 0, result.stderr
    lines = [json.loads(l) for l in result.stdout.splitlines()]
    assert len(lines) >= 15 and lines[0]["type"] == "YMR" and len(lines[0]["mag"]) == 3


@pytest.mark.parametrize("args,code", [
    (["info"], 2),
    (["info", "--port", FAST, "--baud", "1234"], 2),
    (["register", "write", "1", "x", "--port", FAST], 2),
    (["register", "write", "23", "1", "2", "--port", FAST], 2),
    (["frobnicate"], 2),
    (["info", "--port", "vnsim://?colour=blue"], 78),
    (["info", "--port", "vnsim://?speed=fast"], 78),
    (["info", "--port", "/dev/does-not-exist"], 69),
    (["register", "read", "99", "--port", FAST], 2),          # an unknown register: a bad argument
])
def test_usage_and_configuration_errors(args, code):
    result = vnhost(*args)
    assert result.returncode == code, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("variant,code,words", [
    ({"silent": True}, 69, "no answer"),
    ({"garbage": True}, 76, "parses"),
    ({"error_code": 7}, 76, "device error 7"),
    ({"error_code": 12, "hex_errors": True}, 76, "device error 12"),
])
def test_misbehaving_devices_give_one_line_and_a_distinct_code(variant, code, words):
    with serve_on_pty(FakeVN100(**variant)) as path:
        result = vnhost("info", "--port", path, timeout=120)
    assert result.returncode == code, result.stderr
    assert words in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr


def test_busy_port_is_75():
    with SimProcess() as sim:
        from vnhost.device import Device
        holder = Device.open(sim.path)
        try:
            result = vnhost("info", "--port", sim.path)
        finally:
            holder.close()
    assert result.returncode == 75 and "in use by process {}".format(os.getpid()) in result.stderr
