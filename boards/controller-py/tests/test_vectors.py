"""The spec's golden vectors (docs/protocol.md section 7) and the other
numbers the spec states, checked against pepper_link."""

import unittest
import zlib

from pepper_link.framing import (
    MAX_ENCODED_LEN,
    MAX_FRAME_LEN,
    FrameDecoder,
    cobs_encode,
    crc32,
    decode_frame,
    encode_frame,
)
from pepper_link.messages import (
    Ack,
    Arrived,
    Classify,
    ErrorReport,
    Heartbeat,
    MoveTo,
    Pose,
    Verdict,
    decode_message,
    encode_message,
)

import spec

NAMES = [
    "classify", "move_to", "ack", "arrived", "verdict", "error_reply", "error_notice", "heartbeat",
    "classify_target",
]


class GoldenVectors(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.block = spec.vector_block(spec.spec_text())
        cls.vectors = spec.vectors(cls.block)

    def test_the_spec_has_every_vector(self):
        self.assertEqual([v[0] for v in self.vectors], NAMES)

    def test_the_spec_block_equals_the_rust_golden_file(self):
        golden = (spec.repo_root() / "agent/core/tests/golden/protocol_vectors.txt").read_text()
        self.assertEqual(spec.vectors(golden), self.vectors)

    def test_values_encode_to_the_message_bytes(self):
        for name, value, message, _, _ in self.vectors:
            with self.subTest(name):
                self.assertEqual(encode_message(spec.message_from_debug(value)).hex(" "), message.hex(" "))

    def test_message_bytes_decode_to_the_values(self):
        for name, value, message, _, _ in self.vectors:
            with self.subTest(name):
                msg, rest = decode_message(message)
                self.assertEqual(rest, b"")
                self.assertEqual(msg, spec.message_from_debug(value))

    def test_crc_of_the_message_bytes(self):
        for name, _, message, crc, _ in self.vectors:
            with self.subTest(name):
                self.assertEqual(crc32(message), crc)

    def test_frames_are_encoded_byte_for_byte(self):
        for name, value, _, _, frame in self.vectors:
            with self.subTest(name):
                self.assertEqual(encode_frame(spec.message_from_debug(value)).hex(" "), frame.hex(" "))

    def test_frames_decode_through_the_receiver(self):
        d = FrameDecoder()
        stream = b"".join(v[4] for v in self.vectors)
        got = d.feed(stream)
        self.assertEqual(got, [spec.message_from_debug(v[1]) for v in self.vectors])
        self.assertEqual(d.frames, len(self.vectors))
        self.assertEqual(d.total_dropped(), 0)
        for name, value, _, _, frame in self.vectors:
            with self.subTest(name):
                self.assertEqual(frame[-1], 0)
                self.assertNotIn(0, frame[:-1])
                self.assertEqual(decode_frame(frame[:-1]), spec.message_from_debug(value))

    def test_every_single_bit_flip_of_a_golden_frame_is_dropped(self):
        flips = 0
        for name, _, _, _, frame in self.vectors:
            for i in range(len(frame) - 1):
                for bit in range(8):
                    bad = bytearray(frame)
                    bad[i] ^= 1 << bit
                    d = FrameDecoder()
                    got = d.feed(bytes(bad) + b"\x00")
                    msgs = [g for g in got if not isinstance(g, Exception)]
                    self.assertEqual(msgs, [], f"{name}: flip of byte {i} bit {bit} decoded")
                    flips += 1
        self.assertGreater(flips, 1500)

    def test_the_verdict_walkthrough(self):
        v = dict((n, (m, f)) for n, _, m, _, f in self.vectors)["verdict"]
        message, frame = v
        # `04` tag, `01` seq, `ac 02` pepper 300, `01` mature, certainty 0.75, ...
        self.assertEqual(message[:5], bytes([0x04, 0x01, 0xAC, 0x02, 0x01]))
        self.assertEqual(message[5:9], bytes.fromhex("0000403f"))
        self.assertEqual(message[9:12], bytes([2, 0, 2]))
        self.assertEqual(crc32(message).to_bytes(4, "little"), bytes.fromhex("edc56c09"))
        # Four zeros removed: the code bytes are 06, 01, 04, 0a, 05.
        codes, i = [], 0
        while i < len(frame) - 1:
            codes.append(frame[i])
            i += frame[i]
        self.assertEqual(codes, [0x06, 0x01, 0x04, 0x0A, 0x05])
        self.assertEqual(message.count(0), 4)

    def test_the_classify_target_walkthrough(self):
        by_name = dict((n, (v, m)) for n, v, m, _, _ in self.vectors)
        value, message = by_name["classify_target"]
        _, plain = by_name["classify"]
        # Tag 7, seq 2, pepper 301, the pose of [classify], then the target.
        self.assertEqual(message[:4], bytes([0x07, 0x02, 0xAD, 0x02]))
        self.assertEqual(message[4:32], plain[4:32])
        self.assertEqual(message[32:], bytes.fromhex("0000103f 000080be 0000b03f"))
        msg = spec.message_from_debug(value)
        self.assertEqual(msg.target, (0.5625, -0.25, 1.375))
        # 0.25 m in front of the camera, 6.25 cm off its axis.
        local = msg.camera.inverse_transform(msg.target)
        for got, want in zip(local, (0.0, -0.0625, 0.25)):
            self.assertAlmostEqual(got, want, places=6)
        self.assertIsNone(msg.target_problem())
        # Without its target it is the revision-1 Classify (tag 0).
        self.assertEqual(encode_message(Classify(msg.seq, msg.pepper_id, msg.camera))[0], 0)


class StatedNumbers(unittest.TestCase):
    def test_crc_parameters(self):
        self.assertEqual(crc32(b"123456789"), 0xCBF43926)
        self.assertEqual(crc32(b"123456789"), zlib.crc32(b"123456789"))
        # The residue (register before xorout) of a message followed by its CRC.
        for data in (b"", b"123456789", bytes(range(60))):
            whole = data + crc32(data).to_bytes(4, "little")
            self.assertEqual(crc32(whole) ^ 0xFFFFFFFF, 0xDEBB20E3)

    def test_varint_examples(self):
        self.assertEqual(encode_message(Ack(128)), bytes([2, 0x80, 0x01]))
        self.assertEqual(encode_message(Ack(300)), bytes([2, 0xAC, 0x02]))

    def test_largest_encodings(self):
        big = 0xFFFFFFFF
        pose = Pose((1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))
        sizes = {
            "Classify": encode_message(Classify(big, big, pose)),
            "MoveTo": encode_message(MoveTo(big, 255, pose)),
            "Ack": encode_message(Ack(big)),
            "Arrived": encode_message(Arrived(big, pose)),
            "Verdict": encode_message(Verdict(big, big, True, 1.0, (0, 1, 2, 3, 4, 5), 1.0, 1.0, True)),
            "Error": encode_message(ErrorReport(big, 0xFFFF, "x" * 32)),
            "Heartbeat": encode_message(Heartbeat(2**64 - 1, 2**64 - 1, big)),
            "ClassifyTarget": encode_message(Classify(big, big, pose, (1.0, 2.0, 3.0))),
        }
        want = {
            "Classify": 39, "MoveTo": 35, "Ack": 6, "Arrived": 34, "Verdict": 32, "Error": 43, "Heartbeat": 22,
            "ClassifyTarget": 51,
        }
        self.assertEqual({k: len(v) for k, v in sizes.items()}, want)
        for k, v in sizes.items():
            frame = encode_frame(decode_message(v)[0])
            self.assertLessEqual(len(frame), MAX_FRAME_LEN, k)

    def test_frame_limits(self):
        self.assertEqual(MAX_ENCODED_LEN, 69)
        self.assertEqual(MAX_FRAME_LEN, 70)
        # One COBS code byte per 254 data bytes: a 68-byte raw frame gains one.
        self.assertEqual(len(cobs_encode(bytes(range(1, 69)))), 69)
        self.assertEqual(len(cobs_encode(bytes(68))), 69)


if __name__ == "__main__":
    unittest.main()
