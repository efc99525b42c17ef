"""The suite never touches the user's home: every test, and every subprocess it starts, has a home of its own."""

import os

from test_cli import vnhost

FAST = "vnsim://?speed=max&motion_start=0"


def test_every_default_location_is_in_the_tests_own_home(isolated_home, real_state):
    from vnhost.files import default_state_dir, state_dir
    watched, _ = real_state
    home = str(isolated_home)
    assert os.path.expanduser("~") == home
    for path in (default_state_dir(), state_dir(), os.environ["XDG_STATE_HOME"], os.environ["XDG_CONFIG_HOME"]):
        assert path.startswith(home + os.sep)
        assert not any(path.startswith(real) for real in watched)


def test_a_subprocess_keeps_its_journal_in_the_tests_home(isolated_home, real_state, tmp_path):
    watched, snapshot = real_state
    before = snapshot()
    # vnhost() drops VNHOST_* from the environment: the XDG default must be the temporary one too
    result = vnhost("record", "--port", FAST, "--seconds", "2", "-o", str(tmp_path / "r.csv"))
    assert result.returncode == 0, result.stderr
    assert os.path.isdir(os.path.join(str(isolated_home), ".local", "share", "vnhost", "journal"))
    assert snapshot() == before, "vnhost record wrote into {}".format(watched)


def test_temporary_folders_made_by_a_test_are_in_its_home(isolated_home):
    import tempfile
    made = tempfile.mkdtemp()
    assert made.startswith(str(isolated_home) + os.sep)
