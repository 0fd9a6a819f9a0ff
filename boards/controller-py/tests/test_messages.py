"""Messages: round trips, range checks on encoding, poses."""

import math
import random
import struct
import unittest

from pepper_link.messages import (
    Ack,
    Arrived,
    Classify,
    ErrorCode,
    ErrorReport,
    Heartbeat,
    MoveTo,
    Pose,
    Verdict,
    decode_message,
    encode_message,
    reply_seq,
    request_seq,
)


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def random_pose(rng):
    q = [rng.gauss(0, 1) for _ in range(4)]
    n = math.sqrt(sum(v * v for v in q))
    return Pose([f32(rng.uniform(-2, 2)) for _ in range(3)], [f32(v / n) for v in q])


def random_message(rng):
    u32 = lambda: rng.choice([0, 1, 127, 128, 16383, 16384, 2**31, 2**32 - 1, rng.randrange(2**32)])
    k = rng.randrange(8)
    if k == 0:
        return Classify(u32(), u32(), random_pose(rng))
    if k == 7:
        return Classify(u32(), u32(), random_pose(rng), tuple(f32(rng.uniform(-2, 2)) for _ in range(3)))
    if k == 1:
        return MoveTo(u32(), rng.randrange(256), random_pose(rng))
    if k == 2:
        return Ack(u32())
    if k == 3:
        return Arrived(u32(), random_pose(rng))
    if k == 4:
        vps = tuple(rng.randrange(6) for _ in range(rng.randint(0, 6)))
        return Verdict(u32(), u32(), rng.random() < 0.5, f32(rng.random()), vps, f32(rng.uniform(-1, 1)), f32(rng.random()), rng.random() < 0.5)
    if k == 5:
        text = "".join(rng.choice("abc é€") for _ in range(rng.randint(0, 12)))
        return ErrorReport.new(rng.choice([None, u32()]), rng.randrange(65536), text)
    return Heartbeat(rng.randrange(2**64), rng.randrange(2**64), u32())


class RoundTrip(unittest.TestCase):
    def test_random_messages_round_trip(self):
        rng = random.Random(1)
        for _ in range(3000):
            m = random_message(rng)
            data = encode_message(m)
            self.assertLessEqual(len(data), 64)
            got, rest = decode_message(data + b"\xaa")
            self.assertEqual(got, m)
            self.assertEqual(rest, b"\xaa")

    def test_seq_accessors(self):
        m = MoveTo(7, 2, Pose.identity())
        self.assertEqual((request_seq(m), reply_seq(m)), (7, None))
        a = Arrived(7, Pose.identity())
        self.assertEqual((request_seq(a), reply_seq(a)), (None, 7))
        self.assertIsNone(reply_seq(ErrorReport(None, ErrorCode.BUSY, "x")))
        self.assertEqual(reply_seq(ErrorReport(9, ErrorCode.BUSY, "x")), 9)


class RangeChecks(unittest.TestCase):
    def test_out_of_range_fields_are_refused_with_their_name(self):
        p = Pose.identity()
        bad = {
            "classify.seq": Classify(-1, 1, p),
            "classify.pepper_id": Classify(1, 2**32, p),
            "move.viewpoint": MoveTo(1, 256, p),
            "verdict.mature": Verdict(1, 1, 1, 0.5, (0,), 0.0, 0.0, False),
            "verdict.viewpoints has 7": Verdict(1, 1, True, 0.5, (0,) * 7, 0.0, 0.0, False),
            "error.code": ErrorReport(None, 65536, ""),
            "error.text is 33": ErrorReport(None, 1, "a" * 33),
            "heartbeat.nonce": Heartbeat(2**64, 0, 0),
            "verdict.certainty": Verdict(1, 1, True, 1e39, (0,), 0.0, 0.0, False),
            "classify.target": Classify(1, 1, p, (0.0, 1e39, 0.0)),
        }
        for name, m in bad.items():
            with self.subTest(name):
                with self.assertRaises(ValueError) as e:
                    encode_message(m)
                self.assertIn(name.split(" ")[0], str(e.exception))

    def test_error_text_is_cut_at_a_character_boundary(self):
        e = ErrorReport.new(None, ErrorCode.INTERNAL, "a" * 31 + "é")
        self.assertEqual(len(e.text.encode()), 31)
        self.assertEqual(ErrorReport.new(3, 1, "out of reach").text, "out of reach")
        self.assertEqual(len(ErrorReport.new(3, 1, "€" * 20).text.encode()), 30)


class Targets(unittest.TestCase):
    # The camera of viewpoint 0 of a pepper at (0.6, 0, 0.9): 0.25 m before
    # it, looking along base +x (the dataset-format example pose).
    CAMERA = Pose((0.35, 0.0, 0.9), (0.5, -0.5, 0.5, -0.5))

    def test_a_target_makes_tag_7_with_the_target_last(self):
        plain = encode_message(Classify(2, 301, self.CAMERA))
        named = encode_message(Classify(2, 301, self.CAMERA, (0.6, 0.01, 0.9)))
        self.assertEqual((plain[0], named[0]), (0, 7))
        self.assertEqual(named[1:len(plain)], plain[1:])
        self.assertEqual(named[len(plain):], struct.pack("<3f", 0.6, 0.01, 0.9))
        got, rest = decode_message(named)
        self.assertEqual((got.target, rest), ((f32(0.6), f32(0.01), f32(0.9)), b""))
        # One byte short of its target: not a message, at the end.
        from pepper_link.messages import MessageDecodeError

        with self.assertRaises(MessageDecodeError) as e:
            decode_message(named[:-1])
        self.assertIn("classify.target", str(e.exception))
        with self.assertRaises(MessageDecodeError) as e:
            decode_message(b"\x08" + named[1:])
        self.assertIn("unknown message tag 8", str(e.exception))

    def test_target_problems_are_the_agents_texts(self):
        c = lambda t: Classify(1, 1, self.CAMERA, t)
        self.assertIsNone(Classify(1, 1, self.CAMERA).target_problem())
        self.assertIsNone(c((0.62, 0.01, 0.93)).target_problem())
        local = self.CAMERA.inverse_transform((0.62, 0.01, 0.93))
        for got, want in zip(local, (-0.01, -0.03, 0.27)):
            self.assertAlmostEqual(got, want)
        self.assertEqual(c((0.0, 0.0, 0.9)).target_problem(), "target not in front (z -0.35 m)")
        self.assertEqual(c((2.5, 0.0, 0.9)).target_problem(), "target beyond 2 m (z 2.15 m)")
        self.assertEqual(c((0.6, math.nan, 0.9)).target_problem(), "target not finite")
        with self.assertRaises(ValueError):
            Classify(1, 1, self.CAMERA, (0.6, 0.0))


class Poses(unittest.TestCase):
    def test_problems(self):
        self.assertIsNone(Pose.identity().problem())
        self.assertIn("xyz", Pose((math.nan, 0, 0), (0, 0, 0, 1)).problem())
        self.assertIn("xyzw", Pose((0, 0, 0), (0, 0, 0, math.inf)).problem())
        self.assertIn("xyz", Pose((1e39, 0, 0), (0, 0, 0, 1)).problem())  # inf as f32
        self.assertEqual(Pose((0, 0, 0), (0, 0, 0, 2)).problem(), "quaternion norm 2, not 1")
        self.assertIsNone(Pose((0, 0, 0), (0, 0, 0, 1.0005)).problem())
        self.assertIsNotNone(Pose((0, 0, 0), (0, 0, 0, 1.0015)).problem())
        with self.assertRaises(ValueError):
            Pose((0, 0), (0, 0, 0, 1))

    def test_rotation_follows_xyzw_order(self):
        h = math.sqrt(0.5)
        about_z = Pose((1.0, 2.0, 3.0), (0.0, 0.0, h, h))  # 90 degrees about z
        x = about_z.rotate((1.0, 0.0, 0.0))
        self.assertAlmostEqual(x[0], 0.0)
        self.assertAlmostEqual(x[1], 1.0)
        self.assertAlmostEqual(about_z.transform((0.0, 0.0, 0.0))[2], 3.0)
        # The dataset-format example pose: a camera looking along base +x
        # (its z axis) with its y axis down (base -z).
        p = Pose((0.35, 0.0, 0.9), (0.5, -0.5, 0.5, -0.5))
        for v, want in (((0, 0, 1), (1, 0, 0)), ((0, 1, 0), (0, 0, -1)), ((1, 0, 0), (0, -1, 0))):
            got = p.rotate(v)
            for a, b in zip(got, want):
                self.assertAlmostEqual(a, b)


if __name__ == "__main__":
    unittest.main()
