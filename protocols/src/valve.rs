//! The actuator message: the controller's valve set-points.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Fill and dump flow set-points, in normal cubic metres of free gas per second (Nm3/s).
///
/// Both are non-negative; the plant clamps each to its valve's range, so a command is never
/// rejected, only limited.
#[derive(Debug, Clone, Copy, PartialEq, Default, JsonSchema, Serialize, Deserialize)]
pub struct ValveCommand {
    /// Fill valve set-point (gas supply into the bags), Nm3/s.
    pub fill: f64,
    /// Dump valve set-point (bags to sea), Nm3/s.
    pub dump: f64,
}

impl ValveCommand {
    /// Both valves shut: what a fail-safe board commands.
    pub const CLOSED: ValveCommand = ValveCommand {
        fill: 0.0,
        dump: 0.0,
    };

    /// A net flow (positive fills, negative dumps) split onto the two valves.
    pub fn from_net_flow(net: f64) -> Self {
        if net.is_nan() {
            ValveCommand::CLOSED
        } else if net >= 0.0 {
            ValveCommand {
                fill: net,
                dump: 0.0,
            }
        } else {
            ValveCommand {
                fill: 0.0,
                dump: -net,
            }
        }
    }

    /// Net commanded flow, positive filling.
    pub fn net(&self) -> f64 {
        self.fill - self.dump
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn net_flow_goes_to_one_valve() {
        assert_eq!(
            ValveCommand::from_net_flow(0.2),
            ValveCommand {
                fill: 0.2,
                dump: 0.0
            }
        );
        assert_eq!(
            ValveCommand::from_net_flow(-1.5),
            ValveCommand {
                fill: 0.0,
                dump: 1.5
            }
        );
        assert_eq!(ValveCommand::from_net_flow(f64::NAN), ValveCommand::CLOSED);
        assert_eq!(ValveCommand::from_net_flow(-1.5).net(), -1.5);
    }
}
