"""The Barrett's LCM messages: the committed Python is what lcm-gen makes of the ``.lcm``
files, its fingerprints are those LCM's type specification gives for the declared fields,
and the command sender and status receiver speak them."""

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import usn_drake.lcmtypes as lcmtypes
from usn_drake.lcmtypes import lcmt_barrett_command, lcmt_barrett_status
from usn_drake.systems.barrett_lcm import (
    BarrettCommandSender,
    BarrettStatusReceiver,
    barrett_command_message,
    barrett_status_message,
)

TYPES_DIR = Path(lcmtypes.__file__).parent
LCM_FILES = sorted(TYPES_DIR.glob("*.lcm"))
MASK = (1 << 64) - 1


def _spec_fields(lcm_file: Path) -> list[tuple[str, str, list[str]]]:
    """(name, type, dimension sizes) of each member, read from the .lcm text (constants and
    comments skipped): the subset of the LCM grammar these files use."""
    body = re.sub(r"//[^\n]*", "", lcm_file.read_text()).split("{", 1)[1].rsplit("}", 1)[0]
    fields = []
    for statement in (s.strip() for s in body.split(";")):
        if not statement or statement.startswith("const"):
            continue
        m = re.fullmatch(r"(\w+)\s+(\w+)((?:\s*\[\s*\w+\s*\])*)", statement)
        assert m, f"{lcm_file.name}: cannot read {statement!r}"
        fields.append((m.group(2), m.group(1), re.findall(r"\[\s*(\w+)\s*\]", m.group(3))))
    return fields


def _hash_char(v: int, c: int) -> int:
    signed = v - (1 << 64) if v >> 63 else v      # lcm-gen hashes in signed 64-bit integers
    return (((signed << 8) ^ (signed >> 55)) + c) & MASK


def _hash_string(v: int, s: str) -> int:
    v = _hash_char(v, len(s))
    for c in s.encode():
        v = _hash_char(v, c)
    return v


def _spec_fingerprint(fields) -> int:
    """LCM's fingerprint of a struct of primitive members: each member's name, type and
    dimensions hashed in order, then rotated left by one bit (the packed fingerprint)."""
    v = 0x12345678
    for name, typ, dims in fields:
        v = _hash_string(_hash_string(v, name), typ)
        v = _hash_char(v, len(dims))
        for size in dims:
            v = _hash_char(v, 0 if size.isdigit() else 1)   # fixed or variable length
            v = _hash_string(v, size)
    return ((v << 1) & MASK) + (v >> 63)


def test_both_messages_are_defined():
    assert [f.stem for f in LCM_FILES] == ["lcmt_barrett_command", "lcmt_barrett_status"]


@pytest.mark.parametrize("cls", [lcmt_barrett_command, lcmt_barrett_status], ids=lambda c: c.__name__)
def test_generated_fields_and_fingerprint_match_the_lcm_file(cls):
    fields = _spec_fields(TYPES_DIR / f"{cls.__name__}.lcm")
    assert list(cls.__slots__) == [name for name, _, _ in fields]
    assert list(cls.__typenames__) == [typ for _, typ, _ in fields]
    assert [d or [] for d in cls.__dimensions__] == [dims for _, _, dims in fields]
    assert cls._get_hash_recursive([]) == _spec_fingerprint(fields)


def test_the_spec_fingerprint_is_lcms():
    """The hash above, on a struct whose fingerprint lcm-gen printed: 0x8ef854fffc372f9c before
    the rotation, for ``int64_t utime; int32_t n; double x[n];``."""
    fields = [("utime", "int64_t", []), ("n", "int32_t", []), ("x", "double", ["n"])]
    raw = 0x8ef854fffc372f9c
    assert _spec_fingerprint(fields) == ((raw << 1) & MASK) + (raw >> 63)


def test_committed_python_is_what_lcm_gen_makes(tmp_path):
    lcm_gen = shutil.which("lcm-gen") or str(Path(__import__("sys").executable).parent / "lcm-gen")
    if not Path(lcm_gen).exists():
        pytest.skip("lcm-gen not installed (pip install lcm)")
    subprocess.run([lcm_gen, "-p", "--ppath", str(tmp_path), *map(str, LCM_FILES)], check=True)
    made = sorted(p.name for p in (tmp_path / "lcmtypes").glob("*.py"))
    assert made == ["__init__.py", "lcmt_barrett_command.py", "lcmt_barrett_status.py"]
    for name in made:
        assert (tmp_path / "lcmtypes" / name).read_text() == (TYPES_DIR / name).read_text(), \
            f"usn_drake/lcmtypes/{name} differs from lcm-gen's: regenerate it (see its .lcm file)"


def test_command_round_trip_and_checks():
    msg = barrett_command_message([0.1, 1.0, 1.1, 1.2], 2_000_000, [0.0, 4.0, 4.0, 4.0])
    back = lcmt_barrett_command.decode(msg.encode())
    assert back.utime == 2_000_000 and back.control_mode == lcmt_barrett_command.MODE_POSITION
    assert list(back.position) == [0.1, 1.0, 1.1, 1.2] and list(back.torque) == [0.0, 4.0, 4.0, 4.0]
    assert list(back.velocity) == [0.0] * 4
    with pytest.raises(ValueError, match="4 motor angles, got 3"):
        barrett_command_message([0.0, 1.0, 1.0], 0)
    with pytest.raises(ValueError, match="torque limits"):
        barrett_command_message([0.0] * 4, 0, [0.0, -1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="torque limits"):
        BarrettCommandSender(float("nan"))


def test_sender_puts_the_grip_on_the_flexion_motors():
    sender = BarrettCommandSender(grip_torque=3.0)
    context = sender.CreateDefaultContext()
    context.SetTime(0.25)
    sender.get_input_port().FixValue(context, [0.2, 1.5, 1.6, 1.7])
    msg = sender.get_output_port().Eval(context)
    assert msg.utime == 250_000 and msg.control_mode == lcmt_barrett_command.MODE_POSITION
    assert list(msg.position) == [0.2, 1.5, 1.6, 1.7] and list(msg.torque) == [0.0, 3.0, 3.0, 3.0]


def test_receiver_reports_joints_and_motor_torques():
    receiver = BarrettStatusReceiver([f"j{i}" for i in range(8)])
    context = receiver.CreateDefaultContext()
    q, v = np.linspace(0.1, 0.8, 8), np.linspace(-0.4, 0.3, 8)
    msg = barrett_status_message(q, v, [0.1, 0.2, 0.3, 0.4], [0.0, 1.0, 2.0, 3.0], 7)
    receiver.get_input_port().FixValue(context, lcmt_barrett_status.decode(msg.encode()))
    np.testing.assert_array_equal(receiver.GetOutputPort("state_measured").Eval(context), np.concatenate([q, v]))
    np.testing.assert_array_equal(receiver.GetOutputPort("torque_measured").Eval(context), [0.0, 1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="4 motor positions and torques"):
        barrett_status_message(q, v, [0.1, 0.2], [0.0, 1.0], 7)
