//! Every MCAP topic of a gateway recording (as [`keys`](crate::keys) is for the Zenoh keys):
//! the live recording (`input`, `outputs`, `run`) and the field-log tools (`logs`) take them
//! from here. Their one home is [`logbook::topics`], below both the gateway and the bench (whose
//! post-mortem reads gateway recordings); this module keeps the gateway's path to them.

pub use logbook::topics::*;
