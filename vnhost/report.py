"""What ``vnhost info`` reports: the device's identity and its magnetometer calibration registers."""

from .registers import (AsyncDataOutputFrequency, AsyncDataOutputType, CalculatedMagCal, MagCalControl,
                        MagCompensation, SerialBaudRate)


def _solution(value):
    return None if value is None else {"C": [list(row) for row in value.C], "B": list(value.B)}


def device_summary(device):
    """The JSON of ``vnhost info``; a register the device lacks (error 8) reads as null."""
    info = device.info or device.identify()
    baud = device.read_optional(SerialBaudRate)
    ador = device.read_optional(AsyncDataOutputType)
    rate = device.read_optional(AsyncDataOutputFrequency)
    control = device.read_optional(MagCalControl)
    return {
        "model": info.model,
        "hardware_revision": info.hardware_revision,
        "serial_number": info.serial_number,
        "firmware": info.firmware,
        "baud": None if baud is None else baud.baud,
        "async_type": None if ador is None else ador.ador,
        "async_rate": None if rate is None else rate.rate,
        "mag_compensation": _solution(device.read_optional(MagCompensation)),
        "mag_cal_control": None if control is None else {
            "hsi_mode": control.hsi_mode, "hsi_output": control.hsi_output,
            "converge_rate": control.converge_rate},
        "calculated_mag_cal": _solution(device.read_optional(CalculatedMagCal)),
    }


def _matrix_lines(solution, indent="    "):
    if solution is None:
        return [indent + "(not on this device)"]
    rows = ["{}C = [{}]".format(indent, "  ".join("%+.6f" % v for v in solution["C"][0]))]
    rows += ["{}    [{}]".format(indent, "  ".join("%+.6f" % v for v in row)) for row in solution["C"][1:]]
    rows.append("{}B = [{}] G".format(indent, "  ".join("%+.6f" % v for v in solution["B"])))
    return rows


def format_summary(summary, generation):
    """``device_summary`` for a person."""
    from .protocol import ASYNC_TYPES
    lines = [
        "model:              {}".format(summary["model"]),
        "hardware revision:  {}".format(summary["hardware_revision"]),
        "serial number:      {}".format(summary["serial_number"]),
        "firmware:           {} ({}.x)".format(summary["firmware"], generation),
        "baud:               {}".format(summary["baud"]),
        "async output:       {} at {} Hz".format(
            "VN" + ASYNC_TYPES[summary["async_type"]] if ASYNC_TYPES.get(summary["async_type"])
            else summary["async_type"], summary["async_rate"]),
    ]
    control = summary["mag_cal_control"]
    if control is not None:
        value = MagCalControl(**control)
        mode, output = value.mode(generation), value.output(generation)
        lines.append("register 44:        HSIMode {} ({}), HSIOutput {} ({}), ConvergeRate {}".format(
            value.hsi_mode, mode.value if mode else "undefined on this firmware",
            value.hsi_output, output.value if output else "undefined on this firmware",
            value.converge_rate))
    lines.append("register 23 (magnetometer compensation, m_comp = C (m - B)):")
    lines += _matrix_lines(summary["mag_compensation"])
    lines.append("register 47 (calculated on board):")
    lines += _matrix_lines(summary["calculated_mag_cal"])
    return "\n".join(lines)
