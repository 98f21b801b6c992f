//! The phase a board reports, on each of its links: its controller's [`Phase`], or aborted (a
//! surface `abort` command overrides the controller). The one place that maps it to and from
//! the wire: the CAN `ControllerStatus` and the MAVLink `SALVAGE_TELEMETRY`.

use protocols::catalog::messages;
use protocols::mavlink::dialect::salvage;

use crate::controller::Phase;

/// The phase on the CAN `ControllerStatus` (`Aborted` in the DBC's value table, after the
/// controller's four phases, for an aborted lift).
pub fn to_can(phase: Phase, aborted: bool) -> messages::Phase {
    if aborted {
        return messages::Phase::Aborted;
    }
    match phase {
        Phase::Inflate => messages::Phase::Inflate,
        Phase::Ascend => messages::Phase::Ascend,
        Phase::Hold => messages::Phase::Hold,
        Phase::Schedule => messages::Phase::Schedule,
    }
}

/// The controller's phase a `ControllerStatus` reports; `None` for an aborted lift or a value
/// this bench does not know.
pub fn from_can(phase: messages::Phase) -> Option<Phase> {
    Some(match phase {
        messages::Phase::Inflate => Phase::Inflate,
        messages::Phase::Ascend => Phase::Ascend,
        messages::Phase::Hold => Phase::Hold,
        messages::Phase::Schedule => Phase::Schedule,
        messages::Phase::Aborted | messages::Phase::Other(_) => return None,
    })
}

/// The phase on the MAVLink `SALVAGE_TELEMETRY`.
pub fn to_mavlink(phase: Phase, aborted: bool) -> salvage::SalvagePhase {
    use salvage::SalvagePhase::*;
    if aborted {
        return SALVAGE_PHASE_ABORT;
    }
    match phase {
        Phase::Inflate => SALVAGE_PHASE_INFLATE,
        Phase::Ascend => SALVAGE_PHASE_ASCEND,
        Phase::Hold => SALVAGE_PHASE_HOLD,
        Phase::Schedule => SALVAGE_PHASE_SCHEDULE,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_phase_survives_the_can_status_and_an_abort_reads_as_none() {
        for p in [Phase::Inflate, Phase::Ascend, Phase::Hold, Phase::Schedule] {
            assert_eq!(from_can(to_can(p, false)), Some(p));
            assert_eq!(to_can(p, true), messages::Phase::Aborted);
            assert_eq!(from_can(to_can(p, true)), None);
            assert_eq!(
                to_mavlink(p, true),
                salvage::SalvagePhase::SALVAGE_PHASE_ABORT
            );
        }
    }
}
