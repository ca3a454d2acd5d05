#!/usr/bin/env python3
"""A bridge on a pseudo-tty that sends no sample, for the page test: prints the pty's path on its
first line, then writes until killed.
  pty_bridge.py heartbeat   binary heartbeat frames ("bridge connected, no sensor",
                            protocol/FORMAT.md) every 250 ms, as a bridge whose sensor is unwired
  pty_bridge.py lines       text lines of 6 numbers (a logger's ax..mz) at 50 Hz, which --format
                            ascii refuses (a line holds 3)
"""
import os
import sys
import time
import tty


def crc16_ccitt(data):
    """CRC-16/CCITT-FALSE over offsets 2..13, as protocol/FORMAT.md defines it."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def heartbeat(seq):
    # version 1, length 0x0A, sequence, chip id 0xFF (a heartbeat: no sensor), gain and data 0.
    body = bytes([1, 0x0A, seq >> 8 & 0xFF, seq & 0xFF, 0xFF, 0, 0, 0, 0, 0, 0, 0])
    crc = crc16_ccitt(body)
    return b'\xa5\x5a' + body + bytes([crc >> 8, crc & 0xFF])


def main():
    mode = sys.argv[1] if len(sys.argv) > 1 else ''
    if mode not in ('heartbeat', 'lines'):
        sys.exit(__doc__)
    master, slave = os.openpty()
    tty.setraw(slave)  # no echo or line discipline on the reader's side
    print(os.ttyname(slave), flush=True)
    seq = 0
    while True:
        if mode == 'heartbeat':
            os.write(master, heartbeat(seq))
            time.sleep(0.25)
        else:
            os.write(master, f'{seq},0.1,0.2,12.5,-30.2,40.1\n'.encode())
            time.sleep(0.02)
        seq = (seq + 1) & 0xFFFF


if __name__ == '__main__':
    main()
