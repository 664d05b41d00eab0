"""Property tests: random operation sequences never leave SCA3000 driver and emulator apart."""

from hypothesis import given
from hypothesis import settings
from hypothesis import strategies as st

from twowheel_ros.devices.sca3000 import driver as sca3000
from twowheel_ros.devices.sca3000.driver import Sca3000Driver
from twowheel_ros.devices.sca3000.emulator import Sca3000Emulator
from twowheel_ros.devices.sca3000.variants import VARIANTS

COUNTS = st.integers(min_value=-6000, max_value=6000)
OPERATIONS = st.one_of(
    st.tuples(st.just('sample'), COUNTS, COUNTS, COUNTS),
    st.tuples(st.just('frame_errors'), st.integers(min_value=0, max_value=3)),
    st.tuples(st.just('stuck'), st.booleans()),
    st.tuples(st.just('read')),
    st.tuples(st.just('ctrl'), st.sampled_from([0x03, 0x04, 0x05]),
              st.integers(min_value=0, max_value=255)),
    st.tuples(st.just('relock')),
    st.tuples(st.just('int_mask'), st.integers(min_value=0, max_value=255)),
)


@settings(max_examples=60, deadline=None)
@given(variant=st.sampled_from(sorted(VARIANTS)),
       burst=st.booleans(),
       operations=st.lists(OPERATIONS, max_size=25))
def test_driver_and_emulator_agree(variant, burst, operations):
    emulator = Sca3000Emulator(variant)
    # The emulator holds one sample until set again: the stuck check is not under test.
    driver = Sca3000Driver(emulator.spi_device(), variant=variant, retries=3,
                           burst_read=burst, stuck_limit=None)
    driver.initialise()
    for op in operations:
        kind = op[0]
        if kind == 'sample':
            emulator.set_sample(*op[1:])
        elif kind == 'frame_errors':
            # At most `retries` corrupt frames in a row: the driver must ride them out.
            emulator.inject_frame_errors(op[1])
        elif kind == 'stuck':
            emulator.set_stuck(op[1])
        elif kind == 'read':
            counts = driver.read_accel_counts()
            assert counts == emulator.sample
            assert all(sca3000.COUNT_MIN <= c <= sca3000.COUNT_MAX for c in counts)
            fx, fy, fz = driver.read_accel_mps2()
            scale = sca3000.STANDARD_GRAVITY_MPS2 / VARIANTS[variant].counts_per_g
            assert (fx, fy, fz) == tuple(c * scale for c in emulator.sample)
        elif kind == 'ctrl':
            driver.write_ctrl(op[1], op[2])
            assert emulator.ctrl[op[1]] == op[2]
            assert driver.read_ctrl(op[1]) == op[2]
        elif kind == 'relock':
            driver.write_register(sca3000.REG_UNLOCK, 0xCC)
            assert not emulator.unlocked
            assert not driver.is_unlocked()
        elif kind == 'int_mask':
            driver.write_register(sca3000.REG_INT_MASK, op[1])
            assert driver.read_register(sca3000.REG_INT_MASK) == emulator.int_mask == op[1]
    emulator.inject_frame_errors(0)
    # Whatever happened, the part is still in normal measurement with its reserved bits.
    assert emulator.measurement_mode == sca3000.MODE_MEAS_NORMAL
    assert emulator.mode & sca3000.MODE_RESERVED_MASK == 0x28
    assert emulator.functional


@settings(max_examples=200, deadline=None)
@given(msb=st.integers(0, 255), lsb=st.integers(0, 255))
def test_decode_matches_the_signed_16_bit_shift(msb, lsb):
    raw = int.from_bytes(bytes([msb, lsb]), 'big', signed=True)
    count = sca3000.decode_count(msb, lsb)
    assert count == raw // 8
    assert sca3000.encode_count(count) == (msb, lsb & 0xF8)
