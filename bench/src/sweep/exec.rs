//! Runs a sweep's cases on worker threads.
//!
//! Standard scoped threads, no pool crate: a run is a whole closed loop (tens to hundreds of
//! milliseconds), so one shared counter handing out the next case balances the threads as well
//! as work stealing would, and a run's result depends only on its case, never on which thread
//! ran it or when. Results come back over a channel to the calling thread, which records them
//! in the order they finish.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;

use super::SweepError;
use super::plan::RunCase;
use super::store::Record;
use crate::sim::{self, RunOptions};
use crate::sink::Discard;

/// One run, as the sweep runs it: no recording, the judge's verdict only. `bench sim` on the
/// case's scenario file gives the same verdict (the judge sees every step whatever the sink).
pub fn run_case(case: &RunCase) -> Record {
    let summary = sim::run(&case.file, &RunOptions::default(), &mut Discard, |_| {});
    Record {
        index: case.index,
        seed: case.seed,
        params: case.params.clone(),
        summary,
    }
}

/// Runs `cases` on `jobs` threads; `done` is called on this thread with each record as it
/// finishes. An error from `done` stops the sweep (the runs under way finish, no new one starts)
/// and is returned.
pub fn execute(
    cases: &[RunCase],
    jobs: usize,
    mut done: impl FnMut(Record) -> Result<(), SweepError>,
) -> Result<(), SweepError> {
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let jobs = jobs.clamp(1, cases.len().max(1));
    std::thread::scope(|s| {
        let (tx, rx) = mpsc::channel::<Record>();
        for _ in 0..jobs {
            let tx = tx.clone();
            let (next, stop) = (&next, &stop);
            s.spawn(move || {
                while !stop.load(Ordering::Relaxed) {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(case) = cases.get(i) else { break };
                    if tx.send(run_case(case)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        let mut result = Ok(());
        for r in rx {
            if let Err(e) = done(r) {
                stop.store(true, Ordering::Relaxed);
                result = Err(e);
                break;
            }
        }
        result
    })
}
