"""rpa_common.stamps against rclpy's own conversions (rclpy.time.Time, builtin_interfaces/Time)."""

from __future__ import annotations

import random

import pytest
from builtin_interfaces.msg import Time as TimeMsg
from rclpy.time import Time
from rosgraph_msgs.msg import Clock
from rpa_common.stamps import NS_PER_S, header_stamp_ns, header_stamp_s, sec_nanosec, stamp_ns, stamp_s
from std_msgs.msg import Header

CASES = [0, 1, 999_999_999, NS_PER_S, 1_734_500_000_123_456_789, 2**31 * NS_PER_S - 1]


@pytest.mark.parametrize("ns", CASES + [random.Random(4).randrange(0, 2**62) for _ in range(50)])
def test_nanoseconds_round_trip_like_rclpy(ns):
    msg = Time(nanoseconds=ns).to_msg()  # rclpy's own split
    assert sec_nanosec(ns) == (msg.sec, msg.nanosec)
    assert stamp_ns(msg) == Time.from_msg(msg).nanoseconds == ns
    assert stamp_ns(TimeMsg(sec=msg.sec, nanosec=msg.nanosec)) == ns
    assert stamp_ns(Time(nanoseconds=ns)) == ns  # an rclpy Time, by its nanoseconds


def test_negative_nanoseconds_split_as_rclpy_would_store_them():
    assert sec_nanosec(-1) == (-1, 999_999_999)
    assert stamp_ns(TimeMsg(sec=-1, nanosec=999_999_999)) == -1


def test_seconds_are_the_float_every_caller_computed():
    msg = TimeMsg(sec=1_734_500_000, nanosec=123_456_789)
    assert stamp_s(msg) == msg.sec + msg.nanosec * 1e-9  # bit-for-bit: no figure moves
    assert stamp_s(msg) == pytest.approx(Time.from_msg(msg).nanoseconds / 1e9, abs=1e-6)
    assert stamp_s(Time(seconds=12, nanoseconds=345)) == pytest.approx(12.000000345, abs=1e-12)


def test_header_and_clock_messages():
    h = Header(stamp=TimeMsg(sec=12, nanosec=345))

    class WithHeader:
        header = h
    assert header_stamp_ns(WithHeader) == 12 * NS_PER_S + 345
    assert header_stamp_s(WithHeader) == 12 + 345e-9
    assert stamp_ns(Clock(clock=TimeMsg(sec=3, nanosec=7)).clock) == 3 * NS_PER_S + 7
