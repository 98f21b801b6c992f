//! What every process a run starts shares: it ends when the bench does, however the bench ends.

use tokio::process::Command;

/// `cmd`, set up so that its process is sent SIGTERM if the bench dies first
/// (`PR_SET_PDEATHSIG`). `kill_on_drop` needs the bench to run its destructors, which a SIGKILL
/// or a crash does not: a test that kills a run would leave its plant, board and gateway
/// running, holding their ports and the bus for whatever starts next. SIGTERM rather than
/// SIGKILL, so that the gateway still finishes its recording. The kernel sends it when the
/// thread that spawned the child ends: `bench` spawns from its runtime's one thread, which
/// lives as long as the process.
pub(super) fn ends_with_the_bench(cmd: &mut Command) -> &mut Command {
    let bench = rustix::process::getpid();
    // SAFETY: the closure runs in the child between fork and exec; it makes two system calls
    // (prctl, getppid), both async-signal-safe, and allocates nothing.
    unsafe {
        cmd.pre_exec(move || {
            rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::TERM))?;
            // The bench ended before the prctl took: the signal would never come.
            if rustix::process::getppid() != Some(bench) {
                return Err(rustix::io::Errno::SRCH.into());
            }
            Ok(())
        })
    }
}
