//! The run's random streams: every one is a ChaCha8 stream of the scenario's seed, told apart by
//! its stream number, so no stream's draws depend on another's.
//!
//! Streams `0 .. SENSOR_STREAMS` belong to the sensors (one per device, in the order of
//! `ids::SensorDevice::ALL`), the streams after them to the `[[faults]]` entries, one each.
//!
//! A leaf: it imports nothing else of this crate.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// How many streams are the sensors'; the faults' streams come after them.
pub const SENSOR_STREAMS: u64 = 64;

/// The noise stream of sensor device `index` in a run with `seed`.
pub fn sensor_rng(seed: u64, index: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index);
    rng
}

/// The random stream of fault entry `index` in a run with `seed`: independent of the sensors'
/// streams (and of every other fault's). The HIL drivers use it for link faults.
pub fn fault_rng(seed: u64, index: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(SENSOR_STREAMS + index as u64);
    rng
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::Rng;

    #[test]
    fn the_fault_streams_are_apart_from_the_sensors() {
        let mut a = fault_rng(1, 0);
        let mut b = fault_rng(1, 1);
        let mut s = ChaCha8Rng::seed_from_u64(1);
        let (x, y, z) = (a.next_u64(), b.next_u64(), s.next_u64());
        assert!(x != y && y != z && x != z);
        assert_eq!(fault_rng(1, 0).next_u64(), x);
        assert_eq!(sensor_rng(1, 0).next_u64(), z);
    }
}
