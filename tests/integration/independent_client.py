#!/usr/bin/python3
"""Talks to firmware-sim with pyserial and a CRC written here, as another program would talk to
real servos: ping, read, write and sync read by hand-built packets."""
import json
import subprocess
import sys

import serial


def crc16(data, crc=0):
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def packet(ident, instruction, params=b""):
    body = bytes([0xFF, 0xFF, 0xFD, 0x00, ident]) + (len(params) + 3).to_bytes(2, "little")
    body += bytes([instruction]) + params
    return body + crc16(body).to_bytes(2, "little")


def read_status(port):
    head = port.read(7)
    assert len(head) == 7 and head[:4] == b"\xff\xff\xfd\x00", f"bad header {head!r}"
    length = int.from_bytes(head[5:7], "little")
    rest = port.read(length)
    assert len(rest) == length, "short status"
    frame = head + rest
    assert crc16(frame[:-2]) == int.from_bytes(frame[-2:], "little"), "bad CRC"
    assert frame[7] == 0x55
    return frame[4], frame[8], frame[9:-2]  # id, error, data


def main():
    sim = subprocess.Popen([sys.argv[1], "--json", "--bus", "arm=vx300s"], stdin=subprocess.PIPE,
                           stdout=subprocess.PIPE, text=True)
    try:
        pty = json.loads(sim.stdout.readline())["buses"][0]["pty"]
        port = serial.Serial(pty, 1000000, timeout=1.0)
        port.write(packet(1, 0x01))
        ident, err, data = read_status(port)
        assert (ident, err) == (1, 0) and int.from_bytes(data[:2], "little") == 1120, data
        port.write(packet(8, 0x02, (0).to_bytes(2, "little") + (2).to_bytes(2, "little")))
        _, _, data = read_status(port)
        assert int.from_bytes(data, "little") == 1020, "ID 8 should be an XM430-W350"
        port.write(packet(1, 0x03, (65).to_bytes(2, "little") + b"\x01"))  # LED on
        assert read_status(port)[1] == 0
        port.write(packet(0xFE, 0x82, (7).to_bytes(2, "little") + (1).to_bytes(2, "little") +
                          bytes(range(1, 10))))
        ids = [read_status(port)[0] for _ in range(9)]
        assert ids == list(range(1, 10)), ids
        print("independent client: 1 passed, 0 failed")
    finally:
        sim.stdin.write("quit\n")
        sim.stdin.flush()
        sim.wait(timeout=5)


if __name__ == "__main__":
    main()
