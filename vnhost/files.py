"""Every file vnhost writes, written one way: atomically and synced, and its path checked first.

``atomic_write`` writes through a temporary file beside the target (fsync, rename, fsync of the
folder), so that after a crash or a power cut the file is the old one or the new one, never empty
or half of either: reports, fits, recordings, the history, backups, the journal, plots.
``output_problem`` says what is wrong with a path before any work starts (a folder that does not
exist, a folder given for a file, no permission), so that a command refuses at once (a usage
error) instead of failing after the device was changed or a recording made. ``misfiled`` says, for
a file given to the wrong command, what it is and which command takes it: one wording and one exit
code (65, the caller's ``RejectedError``) whichever command was given it. No numpy, no click.
"""

import json
import os

#: What a person can do about a port that names no serial device.
BY_ID_HINT = "the serial ports there are: ls -l /dev/serial/by-id/"


def default_state_dir():
    """``$XDG_DATA_HOME/vnhost``, or ``~/.local/share/vnhost`` where XDG_DATA_HOME is not set."""
    base = os.environ.get("XDG_DATA_HOME") or os.path.join(os.path.expanduser("~"), ".local", "share")
    return os.path.join(base, "vnhost")


def state_dir(explicit=None):
    """The state directory (reports, backups, the journal): ``explicit``, else ``VNHOST_STATE_DIR``,
    else the XDG default."""
    if explicit:
        return explicit
    return os.environ.get("VNHOST_STATE_DIR") or default_state_dir()


def fsync_dir(directory):
    """fsync a folder (a rename in it is then on disk); best effort."""
    try:
        dirfd = os.open(directory or ".", os.O_RDONLY)
        try:
            os.fsync(dirfd)
        finally:
            os.close(dirfd)
    except OSError:
        pass


def atomic_write(path, content, mode=None):
    """Write ``content`` (str or bytes) to ``path`` atomically and synced, with the permission bits
    ``mode`` if given (else as the umask leaves them). Raises OSError."""
    directory = os.path.dirname(path) or "."
    tmp = os.path.join(directory, ".{}.{}.tmp".format(os.path.basename(path), os.getpid()))
    data = content.encode("utf-8") if isinstance(content, str) else content
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            if mode is not None:
                os.fchmod(f.fileno(), mode)
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    fsync_dir(directory)


def atomic_json(path, data):
    """``data`` as indented JSON with a final newline, written with ``atomic_write``."""
    atomic_write(path, json.dumps(data, indent=2) + "\n")


def _probe(folder):
    """Whether a file can be made in ``folder``: made and removed (permission bits say nothing
    for root, nor of a read-only or virtual file system)."""
    probe = os.path.join(folder, ".vnhost-probe.{}".format(os.getpid()))
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        return exc.strerror or str(exc)
    os.close(fd)
    os.unlink(probe)
    return None


def output_problem(path):
    """Why ``path`` cannot be written as a file, or None: checked before any work starts."""
    if not path:
        return "the path is empty"
    if os.path.isdir(path):
        return "{} is a folder, not a file".format(path)
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        return "the folder {} does not exist (make it first)".format(folder)
    why = _probe(folder)
    if why:
        return "cannot write in {}: {}".format(folder, why)
    if os.path.exists(path) and not os.access(path, os.W_OK):
        return "no permission to write {}".format(path)
    return None


def folder_problem(path):
    """Why a folder that vnhost makes if missing (the state directory, the backups') cannot be
    written, or None. The folder is made, as it would be anyway."""
    if not path:
        return "the path is empty"
    if os.path.exists(path) and not os.path.isdir(path):
        return "{} is not a folder".format(path)
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        return "{} cannot be made: {}".format(path, exc.strerror or exc)
    why = _probe(path)
    return "cannot write in {}: {}".format(path, why) if why else None


def file_type(data):
    """What a JSON document vnhost wrote is: ``backup``, ``solution``, ``report`` or None."""
    if not isinstance(data, dict):
        return None
    if "registers" in data:
        return "backup"
    if "status" in data:
        return "report"
    if "C" in data and "B" in data:
        return "solution"
    return None


def report_kind(report):
    """``calibrate`` or ``check``: what a report is (a report printed by ``--json`` has no ``kind``)."""
    return report.get("kind") or ("check" if "residual_hard_iron" in report else "calibrate")


def misfiled(path, data, wanted):
    """Why the JSON ``data`` in ``path`` is not ``wanted`` (``recording``, ``solution`` or ``backup``):
    what it is, and which command takes it."""
    what = file_type(data)
    article = {"recording": "samples", "solution": "a solution", "backup": "a register backup"}[wanted]
    if what == "backup":
        return "{} is a register backup, not {}: vnhost restore takes it".format(path, article)
    if what == "solution":
        return ("{} is a solution (C and B, as vnhost fit -o writes it), not {}: vnhost apply and "
                "verify --solution take it".format(path, article))
    if what == "report" and wanted == "recording":
        return ("{} is a {} report that keeps no samples: only the reports kept under the state directory "
                "(vnhost history lists them) have theirs beside them".format(path, report_kind(data)))
    if what == "report" and wanted == "solution":
        return ("{} is a {} report that wrote no solution (status {}, reason {}): there is nothing in it to "
                "apply".format(path, report_kind(data), data.get("status"), data.get("reason")))
    if what == "report":
        return ("{} is a {} report, not {}: vnhost apply takes a calibration report's solution; the backup "
                "it made is {}".format(path, report_kind(data), article, data.get("backup") or "named in it"))
    return "{} is JSON but not a file vnhost writes ({} expected)".format(path, article)
