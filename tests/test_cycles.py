"""The shipped drive cycles: lengths, distances and top speeds as the regulations give them."""

import numpy as np
import pytest

from ddct_gym.cycles import CYCLES, KMH, load_cycle

# (samples at 1 Hz, distance km, v_max km/h, sum of the km/h samples or None): UN GTR No. 15
# Annex 1 (WLTC 3b 23.266 km; the sums are the checksums wltp's tables carry), UNECE R83 (NEDC
# 11.007 km, integrated here by the trapezoid rule), 40 CFR 86 Appendix I (FTP-75 17.77 km,
# 56.7 mph top speed).
EXPECTED = {"wltc_3b": (1801, 23.266, 131.3, 83758.6), "wltc_3a": (1801, 23.194, 131.3, 83496.9),
            "nedc": (1180, 11.007, 120.0, None), "ftp75": (1875, 17.77, 91.25, None)}


@pytest.mark.parametrize("name", CYCLES)
def test_length_distance_and_top_speed(name):
    c = load_cycle(name)
    samples, km, v_max, checksum = EXPECTED[name]
    assert c.time_s.size == samples and c.duration_s == samples - 1
    np.testing.assert_array_equal(np.diff(c.time_s), 1.0)
    assert abs(c.distance_m / 1000 - km) < 0.01
    assert abs(c.v_max_kmh - v_max) < 0.06
    assert c.speed_m_s[0] == c.speed_m_s[-1] == 0.0 and c.speed_m_s.min() == 0.0
    if checksum is not None:
        assert abs(c.speed_m_s.sum() * KMH - checksum) < 0.05


def test_ftp75_repeats_the_first_505_s_of_its_udds():
    v = load_cycle("ftp75").speed_m_s
    np.testing.assert_array_equal(v[1370:], v[1:506])
    assert abs(np.trapezoid(v[:1370]) / 1000 - 11.99) < 0.01  # the UDDS, 7.45 miles


def test_the_header_names_the_source_and_licence():
    for name in CYCLES:
        c = load_cycle(name)
        assert ("EUPL" in c.source) if name != "ftp75" else ("Apache-2.0" in c.source)


def test_a_segment_is_the_trace_between_its_ends():
    c = load_cycle("wltc_3b")
    seg = c.segment(100.5, 50.0)
    assert seg.time_s[0] == 0.0 and seg.duration_s == 50.0
    t = np.linspace(0.0, 50.0, 201)
    np.testing.assert_allclose(seg.speed(t), c.speed(t + 100.5), atol=1e-12)
    assert c.segment().distance_m == c.distance_m


@pytest.mark.parametrize("start, duration", [(-1.0, 10.0), (1790.0, 20.0), (10.0, 0.0), (float("nan"), 5.0)])
def test_a_segment_outside_the_cycle_is_refused(start, duration):
    with pytest.raises(ValueError, match=r"segment|start_s"):
        load_cycle("wltc_3b").segment(start, duration)


def test_an_unknown_cycle_is_refused_by_name():
    with pytest.raises(ValueError, match=r"unknown drive cycle 'wltc_9'.*wltc_3b"):
        load_cycle("wltc_9")
