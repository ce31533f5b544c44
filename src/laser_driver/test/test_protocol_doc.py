"""The examples of doc/PROTOCOL.md are what the device really sends.

Each transcript is replayed on the model, and on the Arduino sketch compiled for this PC.

A transcript line is `<time_s> > <host frame>`, `<time_s> < <device frame>` or
`<time_s> ! <estop|interlock> <state>`. Host lines go through the device's own stream decoder
(so damaged frames and line noise are treated as the device treats them); every device line
must equal, byte for byte, the next frame the model sent.

The sketch (firmware/laser_unit) runs against stand-in Arduino headers (host_check/): this
checks its protocol logic, never the board, for which it is not built here. Its texts are
shorter and its firmware name differs, so free-text fields only have to be text; every seq,
number and checksum must be valid and every numeric field equal to the model's.
"""
from __future__ import annotations

from collections import deque
from pathlib import Path
import re
import shutil
import subprocess

import pytest

from laser_driver.protocol import crc16, decode, encode, Frame, LineDecoder
from laser_driver.simulator import DeviceLimits, DeviceModel

PACKAGE = Path(__file__).resolve().parent.parent
DOC = PACKAGE / 'doc' / 'PROTOCOL.md'
SKETCH = PACKAGE / 'firmware' / 'laser_unit'
NUMBER = re.compile(r'-?[0-9]+(\.[0-9]+)?')
INPUTS = {'estop pressed': ('estop_pressed', True), 'estop released': ('estop_pressed', False),
          'interlock open': ('interlock_closed', False), 'interlock closed': ('interlock_closed', True)}


def transcripts() -> list[list[str]]:
    return [block.strip().splitlines() for block in re.findall(r'```frames\n(.*?)```', DOC.read_text(), re.S)]


def test_the_doc_has_transcripts_using_every_command_and_reply():
    lines = [line for block in transcripts() for line in block]
    assert len(transcripts()) == 5 and len(lines) >= 70
    for command in ('HELLO', 'HB', 'STATUS', 'ARM', 'DISARM', 'AIM', 'FIRE', 'SWEEP', 'STOP', 'ACK', 'NAK', 'FAULT'):
        assert any(f',{command}' in line for line in lines), command


@pytest.mark.parametrize('index', range(5))
def test_transcript_replays_byte_for_byte(index):
    model = DeviceModel(DeviceLimits(), now=0.0)
    decoder = LineDecoder()
    sent: deque[Frame] = deque()
    for line in transcripts()[index]:
        stamp, direction, text = line.split(' ', 2)
        now = float(stamp)
        sent.extend(model.tick(now))
        if direction == '>':
            for item in decoder.feed(text.encode() + b'\n'):
                sent.extend(model.receive(item, now) if isinstance(item, Frame) else model.reject(item))
        elif direction == '!':
            name, value = INPUTS[text]
            setattr(model, name, value)
            sent.extend(model.tick(now))
        else:
            assert sent, f'the doc shows {text!r} at {stamp} s, the device sent nothing'
            assert encode(sent.popleft()).decode().rstrip('\n') == text
    assert not sent, f'the device also sent {[encode(f) for f in sent]}, which the doc does not show'


def test_every_device_frame_in_the_doc_has_a_valid_checksum():
    device_lines = [line.split(' ', 2)[2] for block in transcripts() for line in block if ' < ' in line]
    assert all(decode(text.encode()) for text in device_lines)
    assert f'is `{crc16(b"123456789"):04X}`' in DOC.read_text()      # the check value the doc states


def masked(frame_text: str) -> tuple:
    """The decoded frame with its free-text (non-numeric) fields replaced by a marker."""
    frame = decode(frame_text.encode())
    return frame.seq, frame.command, tuple(a if NUMBER.fullmatch(a) or a == '' else '<text>' for a in frame.args)


@pytest.fixture(scope='module')
def sketch_on_host(tmp_path_factory) -> Path:
    compiler = shutil.which('g++')
    if compiler is None:
        pytest.skip('no g++ to compile the firmware sketch for this PC')
    binary = tmp_path_factory.mktemp('firmware') / 'host_check'
    subprocess.run([compiler, '-std=c++17', '-Wall', '-Wextra', '-Werror', '-I', SKETCH / 'host_check',
                    SKETCH / 'host_check' / 'host_check.cpp', '-o', binary], check=True, capture_output=True)
    return binary


@pytest.mark.parametrize('index', range(5))
def test_the_firmware_sketch_sends_the_frames_of_each_transcript(sketch_on_host, index):
    transcript = transcripts()[index]
    run = subprocess.run([sketch_on_host], input='\n'.join(transcript) + '\n', capture_output=True, text=True,
                         timeout=10, check=True)
    expected = [line.split(' ', 2)[2] for line in transcript if ' < ' in line]
    assert [masked(line) for line in run.stdout.splitlines()] == [masked(line) for line in expected]
