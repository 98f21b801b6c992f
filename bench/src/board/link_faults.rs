//! The scenario's faults on the board's telemetry serial line (`link = "mavlink"` in
//! `[[faults]]`, see `plant_sim::faults`): bytes lost or corrupted with a probability, in both
//! directions, inside the fault's window of plant time. Sans-IO: bytes and the time in, bytes
//! out; each fault entry draws from its own seeded streams, one per direction (the board's
//! bytes out on `plant_sim::faults::fault_rng`, the surface's bytes in on a stream of its own),
//! so a run is reproducible, what one direction carries does not change the faults of the other,
//! and the run's other random streams are untouched.

use plant_sim::faults::{FaultSchedule, Link, LinkFault, LinkFaultWindow, fault_rng};
use protocols::time::SimTime;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// What the injector did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SerialFaultCounts {
    /// Bytes dropped.
    pub lost: u64,
    /// Bytes altered.
    pub corrupted: u64,
}

/// Byte loss and corruption on one serial link.
#[derive(Debug, Clone)]
pub struct SerialFaults {
    /// Each fault with its streams for the bytes out and the bytes in.
    faults: Vec<(LinkFaultWindow, ChaCha8Rng, ChaCha8Rng)>,
    counts: SerialFaultCounts,
}

impl SerialFaults {
    /// The faults of `link` in `schedule`, with the run's `seed`.
    pub fn new(schedule: &FaultSchedule, link: Link, seed: u64) -> SerialFaults {
        let faults = schedule
            .link_faults(link)
            .into_iter()
            .filter(|w| {
                matches!(
                    w.fault,
                    LinkFault::ByteLoss { .. } | LinkFault::Corruption { .. }
                )
            })
            .map(|w| {
                let out = fault_rng(seed, w.index);
                let mut inbound = out.clone();
                // Past the streams of the sensors and of every fault entry.
                inbound.set_stream((1 << 32) + w.index as u64);
                (w, out, inbound)
            })
            .collect();
        SerialFaults {
            faults,
            counts: SerialFaultCounts::default(),
        }
    }

    /// Whether there is anything to inject at all.
    pub fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }

    /// What was done so far.
    pub fn counts(&self) -> SerialFaultCounts {
        self.counts
    }

    /// Applies the faults active at plant time `t` to the board's outgoing `bytes`, in place.
    pub fn apply(&mut self, t: SimTime, bytes: &mut Vec<u8>) {
        self.apply_on(t, bytes, false);
    }

    /// Applies the faults active at plant time `t` to `bytes` coming in from the surface.
    pub fn apply_incoming(&mut self, t: SimTime, bytes: &mut Vec<u8>) {
        self.apply_on(t, bytes, true);
    }

    fn apply_on(&mut self, t: SimTime, bytes: &mut Vec<u8>, incoming: bool) {
        for (w, out, inbound) in &mut self.faults {
            let rng = if incoming { inbound } else { out };
            if !w.window.contains(t) {
                continue;
            }
            match w.fault {
                LinkFault::ByteLoss { probability } => {
                    let before = bytes.len();
                    bytes.retain(|_| rng.random::<f64>() >= probability);
                    self.counts.lost += (before - bytes.len()) as u64;
                }
                LinkFault::Corruption { probability } => {
                    for b in bytes.iter_mut() {
                        if rng.random::<f64>() < probability {
                            // A bit error: flip one of the eight bits.
                            *b ^= 1 << rng.random_range(0..8u32);
                            self.counts.corrupted += 1;
                        }
                    }
                }
                _ => {}
            }
        }
    }
}
