"""A simulated drive packed into frames by opendbc's own packer (opendbc.can.CANPacker),
for the real-car tests of issue #26: the bits, counters and checksums are opendbc's, not
gradientd's, so a strict replay that rejects no frame shows gradientd reads the car's
frames as openpilot writes them.

The drive is first re-expressed in the config's messages (gradientd.can.encode: DBC
physical values per signal); each frame is then packed by the CANPacker of the opendbc DBC
(or file) that defines the message: opendbc rolls every `COUNTER` and computes the
`CHECKSUM` of the DBC families it knows (Honda, Toyota, Chrysler, Subaru global, VW, ...).
A checksum opendbc's packer leaves alone because the DBC names it otherwise (Toyota's
reference names, ENG01SUM ...) is computed with opendbc's own function for the scheme
(opendbc.car.toyota.toyotacan.toyota_checksum), and a counter of another name is counted
here (+1 per frame). A value beyond what its field can carry (a drag torque below 0 in an
unsigned torque field) is sent as the field's limit, as the car's sender would.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from gradientd.can.dbc_sources import resolve
from gradientd.can.encode import encode_drive


def _packers(config: Any) -> list[tuple[Any, set[str]]]:
    """(CANPacker, message names) per DBC file of the config, in its order."""
    from opendbc.can import CANPacker

    data = yaml.safe_load(Path(config.path).read_text())
    names = data["can"]["dbc"]
    out = []
    for name in [names] if isinstance(names, str) else names:
        if name.startswith("opendbc:") and "/" not in name:
            packer = CANPacker(name[len("opendbc:") : -len(".dbc")])
        else:
            packer = CANPacker(str(resolve(name, Path(config.path).parent).path))
        out.append((packer, set(packer.dbc.name_to_msg)))
    return out


def _post_checksum(scheme: str | None) -> Any:
    """opendbc's function for a checksum its packer does not fill (by the field's name)."""
    if scheme == "toyota":
        from opendbc.car.toyota.toyotacan import toyota_checksum

        return toyota_checksum
    return None


def _limits(signal: Any) -> tuple[float, float]:
    """The physical values a DBC signal's raw field can carry."""
    raw = (
        (-(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1)
        if signal.is_signed
        else (0, (1 << signal.length) - 1)
    )
    a, b = (raw[0] * signal.scale + signal.offset, raw[1] * signal.scale + signal.offset)
    return (min(a, b), max(a, b))


def write_opendbc_log(
    drive: Any, config: Any, path: Path, *, fixed: dict[str, float] | None = None
) -> int:
    """The drive through `config`'s mapping, packed by opendbc, as a `candump -L` log;
    returns the number of frames."""
    encoded = encode_drive(drive, config.signals, fixed, db=config.can.db)
    packers = _packers(config)
    frames: list[tuple[float, int, str]] = []
    for rank, (name, trace) in enumerate(encoded.messages.items()):
        message = config.can.db.get_message_by_name(name)
        packer = next(p for p, names in packers if name in names)
        spec = config.can.protections.get(name)
        own_counter = (
            spec.counter[0] if spec and spec.counter and spec.counter[0] != "COUNTER" else None
        )
        checksum = spec.checksum[0] if spec and spec.checksum else None
        post = _post_checksum(spec.scheme) if checksum and checksum != "CHECKSUM" else None
        if checksum and checksum != "CHECKSUM" and post is None:
            raise AssertionError(f"{name}: no opendbc function for checksum {checksum}")
        bits = message.get_signal_by_name(own_counter).length if own_counter else 0
        ident = (
            f"{message.frame_id:08X}" if message.is_extended_frame else f"{message.frame_id:03X}"
        )
        limits = {s.name: _limits(s) for s in message.signals}
        for i, t in enumerate(trace.t_s):
            # what the field can carry (opendbc's packer wraps a negative value of an
            # unsigned field around; a sender sends its field's minimum)
            values = {k: float(v[i]) for k, v in trace.signals.items()}
            for k, (lo, hi) in limits.items():
                if k in values:
                    values[k] = min(max(values[k], lo), hi)
            if own_counter:
                values[own_counter] = float(i % (1 << bits))
            _, data, _ = packer.make_can_msg(name, 0, values)
            data = bytearray(data)
            if post is not None:  # Toyota: the checksum is the frame's last byte
                data[-1] = post(message.frame_id, None, data)
            frames.append((float(t), rank, f"{ident}#{bytes(data).hex().upper()}"))
    frames.sort(key=lambda f: (f[0], f[1]))
    Path(path).write_text("".join(f"({t:.6f}) can0 {body}\n" for t, _, body in frames))
    return len(frames)
