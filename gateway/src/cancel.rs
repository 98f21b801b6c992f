//! Shutdown by cancellation: every task of the gateway holds a [`Cancel`] and ends when it
//! turns, so writers flush before the process exits.

/// A cancellation token: a `watch` receiver that turns true once.
#[derive(Clone)]
pub struct Cancel(pub tokio::sync::watch::Receiver<bool>);

impl Cancel {
    /// Resolves once cancelled (or when the sender is gone).
    pub async fn cancelled(&mut self) {
        while !*self.0.borrow() {
            if self.0.changed().await.is_err() {
                return;
            }
        }
    }
}
