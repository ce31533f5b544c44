"""Frames, checksums and the streaming decoder of the laser unit's line protocol."""
from __future__ import annotations

import pytest

from laser_driver.protocol import (crc16, decode, encode, FaultCode, Frame, FrameError, LineDecoder, MAX_FRAME_LENGTH,
                                   NakReason, parse_int, parse_real, text_arg)

AIM = Frame(42, 'AIM', ('0.300000', '-0.150000'))


def test_crc_is_ccitt_false():
    # The catalogue check value of CRC-16/CCITT-FALSE, and the empty input leaves the initial value.
    assert crc16(b'123456789') == 0x29B1
    assert crc16(b'') == 0xFFFF


def test_encode_and_decode_round_trip():
    data = encode(AIM)
    assert data == b'$42,AIM,0.300000,-0.150000*' + f'{crc16(b"42,AIM,0.300000,-0.150000"):04X}'.encode() + b'\n'
    assert decode(data) == AIM
    assert decode(data.replace(b'\n', b'\r\n')) == AIM          # a CR before the LF is tolerated
    assert decode(encode(Frame(65535, 'ACK', ('1', '')))) == Frame(65535, 'ACK', ('1', ''))  # empty last field


def test_every_single_bit_flip_is_rejected():
    data = encode(AIM)
    for index in range(len(data) - 1):                          # every byte but the line end
        for bit in range(8):
            damaged = bytearray(data)
            damaged[index] ^= 1 << bit
            with pytest.raises(FrameError):
                decode(bytes(damaged))


def test_checksum_rejection_names_the_problem_and_keeps_the_seq():
    line = b'$7,FIRE,100*0000'
    with pytest.raises(FrameError, match=r'bad checksum 0000 \(content gives [0-9A-F]{4}\)') as caught:
        decode(line)
    assert (caught.value.reason, caught.value.seq) == (NakReason.CHECKSUM, 7)


def framed(body: str) -> bytes:
    """A frame with a correct checksum around any body, to test the checks after the CRC."""
    return f'${body}*{crc16(body.encode()):04X}'.encode()


@pytest.mark.parametrize('line, message, seq', [
    (b'7,HB*1234', 'does not start with "\\$"', None),
    (b'$7,HB', 'no "\\*"', 7),
    (b'$7,HB*e640', '4 upper-case hex digits', 7),           # its CRC E640 in lower case
    (framed('07,HB'), 'without leading zeros', None),
    (framed('65536,HB'), 'seq must be', None),
    (framed('7'), 'needs a seq and a command', 7),
    (framed('7,hb'), 'upper-case letters', 7),
    (framed('7,AIM,0.1\t'), 'printable ASCII', 7),
    (b'$7,HB\xff*' + f'{crc16(b"7,HB" + bytes([255])):04X}'.encode(), 'non-ASCII', 7),
])
def test_malformed_frames_are_refused_with_a_reason(line, message, seq):
    with pytest.raises(FrameError, match=message) as caught:
        decode(line)
    assert caught.value.seq == seq


def test_frames_that_cannot_be_sent_are_refused():
    with pytest.raises(FrameError, match='must be printable ASCII without'):
        Frame(1, 'NAK', ('1', 'a, b'))
    with pytest.raises(FrameError, match='seq must be an integer 0..65535'):
        Frame(-1, 'HB')
    with pytest.raises(FrameError, match='longer than 128'):
        encode(Frame(1, 'NAK', ('x' * 120,)))


def test_decoder_reassembles_frames_fed_one_byte_at_a_time():
    stream = encode(AIM) + encode(Frame(43, 'HB')) + encode(Frame(44, 'STOP'))
    decoder = LineDecoder()
    out = [item for byte in stream for item in decoder.feed(bytes([byte]))]
    assert out == [AIM, Frame(43, 'HB'), Frame(44, 'STOP')]


def test_decoder_skips_garbage_interruptions_and_overlong_lines():
    decoder = LineDecoder()
    overlong = b'$1,NAK,' + b'x' * 200 + b'*0000\n'
    chunks = [b'boot v1\r\n\r\n', b'noise' + encode(AIM)[:10], b'$' + encode(AIM)[1:], overlong,
              encode(Frame(2, 'HB'))]
    out = [item for chunk in chunks for item in decoder.feed(chunk)]
    errors = [str(item) for item in out if isinstance(item, FrameError)]
    assert [item for item in out if isinstance(item, Frame)] == [AIM, Frame(2, 'HB')]
    assert errors == ['6 bytes outside any frame', '5 bytes outside any frame', 'frame interrupted by a new "$"',
                      f'line longer than {MAX_FRAME_LENGTH} bytes']


def test_decoder_line_filter_sees_each_frame_and_can_drop_it():
    seen = []
    decoder = LineDecoder(lambda line: seen.append(line) or (None if b'HB' in line else line))
    out = decoder.feed(encode(Frame(1, 'HB')) + encode(AIM))
    assert out == [AIM] and seen == [encode(Frame(1, 'HB'))[:-1], encode(AIM)[:-1]]


def test_argument_formats_are_strict():
    assert parse_real('-0.150000', 'tilt') == -0.15 and parse_int('200', 'ms', 1, 65535) == 200
    for text in ('1e-1', 'nan', 'inf', '+1', '.5', '1.', '01', ''):
        with pytest.raises(FrameError, match='tilt must be a plain decimal'):
            parse_real(text, 'tilt')
    with pytest.raises(FrameError, match='duration_ms must be an integer 1..65535') as caught:
        parse_int('0', 'duration_ms', 1, 65535)
    assert caught.value.reason == NakReason.BAD_ARGUMENTS
    assert text_arg('a, b * $c') == 'a; b ? ?c' and len(text_arg('x' * 100)) == 64


def test_fault_codes_equal_the_laser_state_message():
    laser_state = pytest.importorskip('weed_msgs.msg').LaserState
    for code in FaultCode:
        assert getattr(laser_state, f'FAULT_{code.name}') == code.value
    assert len(FaultCode) == len([name for name in dir(laser_state) if name.startswith('FAULT_')])
