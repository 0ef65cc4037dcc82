//! Stopping a run cleanly on an interrupt (SIGINT, SIGTERM).
//!
//! The program's signal handler (the CLI's, for `run` and `demo`) calls [`request`]; the pipeline asks
//! [`requested`] between stages and at safe points inside long loops (every field-training iteration, every view
//! of the per-view stages) and stops there: the current stage's `.partial` folder is abandoned (removed), the
//! finished stages are kept, and [`crate::run`] returns a [`RunInterrupted`] that says where it stopped.

use std::sync::atomic::{AtomicBool, Ordering};

static REQUESTED: AtomicBool = AtomicBool::new(false);

/// Asks the run to stop at its next safe point; returns whether a stop had already been asked for.
pub fn request() -> bool {
    REQUESTED.swap(true, Ordering::SeqCst)
}

/// Whether a stop has been asked for.
pub fn requested() -> bool {
    REQUESTED.load(Ordering::SeqCst)
}

/// A stage's safe point: `Err` once a stop has been asked for.
pub fn check() -> anyhow::Result<()> {
    if requested() { Err(anyhow::Error::new(Interrupted)) } else { Ok(()) }
}

/// The error of a safe point that found a stop asked for.
#[derive(Debug, thiserror::Error)]
#[error("interrupted")]
pub struct Interrupted;

/// The error of a run that stopped on an interrupt.
#[derive(Debug, thiserror::Error)]
#[error(
    "interrupted {} stage {stage} after {finished} of {total} stages; finished stages are kept",
    if *.running { "during" } else { "before" }
)]
pub struct RunInterrupted {
    /// The stage that was running (`running`) or was to run next.
    pub stage: String,
    pub running: bool,
    /// Stages finished (run or reused) before it.
    pub finished: usize,
    pub total: usize,
}

/// Field-training callbacks that stop training when a stop is asked for.
pub struct StopOnInterrupt;

impl nevstereo_field::Callbacks for StopOnInterrupt {
    fn stop(&mut self) -> bool {
        requested()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_message_says_where_the_run_stopped() {
        let e = RunInterrupted { stage: "coarse_field".into(), running: true, finished: 2, total: 11 };
        assert_eq!(
            e.to_string(),
            "interrupted during stage coarse_field after 2 of 11 stages; finished stages are kept"
        );
        let e = RunInterrupted { running: false, ..e };
        assert!(e.to_string().starts_with("interrupted before stage coarse_field after 2 of 11"));
    }
}
