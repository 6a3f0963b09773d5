//! A judging pass over a finished run's records (replays, outcome judgements): its progress
//! callbacks and how its concurrent tasks are waited for. Below both, so neither imports the other.

use tokio::sync::Semaphore;
use tokio::task::JoinSet;

use crate::error::Error;

/// Progress callbacks of a pass.
pub trait PassObserver: Send + Sync {
    /// `total` items to judge, `done` of them judged by an earlier pass.
    fn planned(&self, _total: usize, _done: usize) {}
    /// One judged.
    fn judged(&self) {}
}

impl PassObserver for () {}

/// Wait for every task; the first error closes `permits` (queued tasks then end without working)
/// and is returned once the running ones have finished. `what` names a task in a panic's error.
pub async fn drain(mut tasks: JoinSet<Result<(), Error>>, permits: &Semaphore, what: &str) -> Result<(), Error> {
    let mut first_error = None;
    while let Some(joined) = tasks.join_next().await {
        if let Err(e) = joined.unwrap_or_else(|e| Err(Error::Plan(format!("{what} panicked: {e}")))) {
            if first_error.is_none() {
                permits.close();
                first_error = Some(e);
            }
        }
    }
    first_error.map_or(Ok(()), Err)
}
