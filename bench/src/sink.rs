//! Where a run's records go: the [`Sink`] every run loop (`bench sim`'s, `bench run`'s) writes
//! to, apart from the loops themselves, so a recorder depends on this and not on a loop.

use plant_sim::{Event, Truth};
use protocols::sensor::Reading;
use protocols::time::SimTime;

use crate::controller::{ControlOutput, ControllerEvent};

/// Where a run's records go. Every method has an empty default, so a sink takes only what it
/// needs; the benchmark's sink takes nothing.
pub trait Sink {
    /// The true state, at the recording rate.
    fn truth(&mut self, _truth: &Truth) {}
    /// A sensor reading as the controller received it.
    fn reading(&mut self, _delivered: SimTime, _reading: &Reading) {}
    /// A control tick.
    fn control(&mut self, _output: &ControlOutput) {}
    /// A plant event.
    fn plant_event(&mut self, _event: &Event) {}
    /// A controller event.
    fn controller_event(&mut self, _time: SimTime, _event: &ControllerEvent) {}
}

/// A sink that keeps nothing.
pub struct Discard;
impl Sink for Discard {}
