//! Forwarding frames between two CAN interfaces.

use crate::error::TransportError;
use crate::interface::CanInterface;

/// Forwards every frame received on `a` to `b` and every frame received on `b` to `a`, until
/// either side fails; returns that error. Use it to put an emulated adapter on a bus (an
/// [`SlcanAdapter`](crate::slcan::SlcanAdapter) on a pty joined to a
/// [`VirtualBus`](crate::hub::VirtualBus)) or to join two buses.
pub async fn bridge(a: &impl CanInterface, b: &impl CanInterface) -> TransportError {
    let a_to_b = async {
        loop {
            let f = match a.recv().await {
                Ok(f) => f,
                Err(e) => return e,
            };
            if let Err(e) = b.send(&f).await {
                return e;
            }
        }
    };
    let b_to_a = async {
        loop {
            let f = match b.recv().await {
                Ok(f) => f,
                Err(e) => return e,
            };
            if let Err(e) = a.send(&f).await {
                return e;
            }
        }
    };
    tokio::select! {
        e = a_to_b => e,
        e = b_to_a => e,
    }
}
