#!/usr/bin/env python3
"""Checks that two `pepper-train evaluate --json` files are byte-identical
except for the wall times (each variety's "seconds" field), e.g. the output of
a baseline binary and of a faster one on the same dataset (issue 13).

Usage: scripts/same-evaluation.py BASE.json NEW.json   (exit 1 on a difference)
"""
import re
import sys

WALL = re.compile(rb'"seconds": *[-+0-9.eE]+')


def scrub(path):
    with open(path, "rb") as f:
        data = f.read()
    n = len(WALL.findall(data))
    return WALL.sub(b'"seconds": X', data), n


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    (a, na), (b, nb) = scrub(sys.argv[1]), scrub(sys.argv[2])
    if na == 0:
        sys.exit(f"{sys.argv[1]}: no \"seconds\" field: not an evaluation JSON?")
    if a != b:
        at = next(i for i, (x, y) in enumerate(zip(a + b"\0", b + b"\0")) if x != y)
        print(f"differ at byte {at} (after scrubbing {na} / {nb} wall times):")
        print("  ", a[max(0, at - 80):at + 80])
        print("  ", b[max(0, at - 80):at + 80])
        sys.exit(1)
    print(f"identical except {na} wall times ({len(a)} bytes)")


if __name__ == "__main__":
    main()
