//! The serial backup sensors' sentences: NMEA 0183 `XDR` at 38400 baud, talker `YX`
//! (transducer).
//!
//! Both ends (plant-sim's serial backup devices and this board) use these names:
//!
//! | device                  | sentence                                          |
//! |-------------------------|---------------------------------------------------|
//! | backup hull pressure    | `$YXXDR,P,<pressure>,P,HULL*hh`  (pascal; `B` bar also read) |
//! | backup inclinometer     | `$YXXDR,A,<pitch>,D,PITCH,A,<roll>,D,ROLL*hh` (degrees) |
//!
//! Pitch and roll travel in one sentence, so they stay from one sampling instant. The
//! transducer name is matched exactly ([`HULL`], [`PITCH`], [`ROLL`]); a sentence with other
//! names, other transducer types, an empty value or only one of the two angles is not a
//! reading and is counted as unrecognised. The talker is not checked.

use protocols::nmea::{Sentence, Transducer, Xdr};
use protocols::sensor::Measurement;

/// Transducer name of the backup hull pressure.
pub const HULL: &str = "HULL";
/// Transducer name of the inclinometer's pitch (positive bow up).
pub const PITCH: &str = "PITCH";
/// Transducer name of the inclinometer's roll.
pub const ROLL: &str = "ROLL";
/// Baud rate of the backup sensors' serial line.
pub const BAUD: u32 = 38_400;

/// The backup reading a sentence carries, if it is one of the sentences above.
pub fn backup_measurement(sentence: &Sentence<'_>) -> Option<Measurement> {
    let xdr = Xdr::parse(sentence).ok()?;
    let find = |name: &str, kind: Transducer| {
        xdr.measurements
            .iter()
            .find(|m| m.name == name && m.transducer == kind)
    };
    if let Some(p) = xdr.measurements.iter().find(|m| m.name == HULL) {
        return p
            .pressure_pa()
            .map(|pressure| Measurement::HullPressure { pressure });
    }
    let pitch = find(PITCH, Transducer::AngleDegrees)?.value?;
    let roll = find(ROLL, Transducer::AngleDegrees)?.value?;
    Some(inclination(pitch.to_radians(), roll.to_radians()))
}

/// The backup inclinometer's measurement.
fn inclination(pitch: f64, roll: f64) -> Measurement {
    Measurement::Inclination { pitch, roll }
}
