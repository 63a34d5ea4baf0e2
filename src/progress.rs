//! Progress display for every stage that can take more than a second: spinners over
//! branch-and-bound leaves, bars over known amounts of work, and plain lines for what a budget cut
//! short. Quiet is a process-wide switch (`--quiet`, and tests, which never see a terminal).

use indicatif::{ProgressBar, ProgressStyle};
use std::sync::atomic::{AtomicBool, Ordering};

static QUIET: AtomicBool = AtomicBool::new(false);

/// Silence every spinner, bar and progress line of this process.
pub fn set_quiet(q: bool) {
    QUIET.store(q, Ordering::Relaxed);
}

pub fn quiet() -> bool {
    QUIET.load(Ordering::Relaxed)
}

/// A spinner counting branch-and-bound leaves (`None` when quiet).
pub fn spinner(quiet: bool, msg: &str) -> Option<ProgressBar> {
    if quiet || self::quiet() {
        return None;
    }
    let pb = ProgressBar::new_spinner();
    pb.set_style(
        ProgressStyle::with_template("{spinner} {msg} {pos} leaves ({per_sec}) {elapsed}")
            .expect("template"),
    );
    pb.set_message(msg.to_string());
    Some(pb)
}

/// A spinner whose message the caller updates (`None` when quiet).
pub fn status(quiet: bool, msg: &str) -> Option<ProgressBar> {
    if quiet || self::quiet() {
        return None;
    }
    let pb = ProgressBar::new_spinner();
    pb.set_style(ProgressStyle::with_template("{spinner} {msg} {elapsed}").expect("template"));
    pb.set_message(msg.to_string());
    Some(pb)
}

/// A bar over `len` units of work (hidden when quiet).
pub fn bar(len: u64, msg: &str, quiet: bool) -> ProgressBar {
    if quiet || self::quiet() {
        return ProgressBar::hidden();
    }
    let pb = ProgressBar::new(len);
    pb.set_style(
        ProgressStyle::with_template("{msg:>10} [{bar:40}] {pos}/{len} {per_sec} ETA {eta}")
            .expect("template")
            .progress_chars("=> "),
    );
    pb.set_message(msg.to_string());
    pb
}

/// One line on stderr (not when quiet): a stage starting or ending, a budget that cut a search.
pub fn line(msg: &str) {
    if !quiet() {
        eprintln!("{msg}");
    }
}

/// Branch-and-bound of `cond` over `region` with a spinner (cleared when done); a line says so
/// when the time or memory budget cut the search short.
pub fn solve<C: crate::bnb::Condition>(
    cond: &C,
    region: &[crate::interval::Interval],
    budget: &crate::bnb::Budget,
    quiet: bool,
    msg: &str,
) -> crate::bnb::Outcome<C::Witness> {
    search(quiet, msg, |pb| crate::bnb::solve(cond, region, budget, pb))
}

/// A branch-and-bound search `run` (given the spinner to count leaves on) with the progress
/// display of `solve`: a spinner, or without a terminal a line before and after, and a line
/// when a budget cut it short.
pub fn search<W>(
    quiet: bool,
    msg: &str,
    run: impl FnOnce(Option<&ProgressBar>) -> crate::bnb::Outcome<W>,
) -> crate::bnb::Outcome<W> {
    let pb = spinner(quiet, msg);
    // Without a terminal (logs, CI) the spinner is invisible: a line per search instead.
    let log = !quiet && !self::quiet() && !std::io::IsTerminal::is_terminal(&std::io::stderr());
    if log {
        line(&format!("  {msg} ..."));
    }
    // ... and a line every ten seconds with the leaves so far, so that a long search is not
    // silent in a log (a C4 pass of a 6-state system runs for minutes).
    let leaves_beat = match (&pb, log) {
        (Some(p), true) => {
            let p = p.clone();
            Some(beat(msg, move || format!("{} leaves so far", p.position())))
        }
        _ => None,
    };
    let out = run(pb.as_ref());
    drop(leaves_beat);
    if let Some(pb) = pb {
        pb.finish_and_clear();
    }
    if log {
        line(&format!(
            "  {msg}: {} leaves in {:.1} s",
            out.stats.leaves(),
            out.stats.elapsed.as_secs_f64()
        ));
    }
    let cut = match out.stop {
        crate::bnb::StopReason::TimeLimit => Some("time limit"),
        crate::bnb::StopReason::MemoryBudget => Some("memory budget"),
        _ => None,
    };
    if let (Some(why), false) = (cut, quiet) {
        line(&format!(
            "  {msg}: {why} reached after {} leaves; the rest of the boxes are unknown",
            out.stats.leaves()
        ));
    }
    out
}

/// A line every `HEARTBEAT` while a computation that shows no progress of its own runs (an SDP
/// solve, a sampled search): no stage stays silent for more than ten seconds. Dropping the
/// guard stops it; quiet processes get none.
pub struct Heartbeat {
    stop: Option<std::sync::mpsc::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// The interval of `Heartbeat` lines.
pub const HEARTBEAT: std::time::Duration = std::time::Duration::from_secs(10);

/// The heartbeat interval: `HEARTBEAT`, or `DOSVERIFY_HEARTBEAT_S` seconds when that is set
/// to a positive number (tests use a short one to see the lines of a short search).
fn interval() -> std::time::Duration {
    std::env::var("DOSVERIFY_HEARTBEAT_S")
        .ok()
        .and_then(|v| v.parse::<f64>().ok())
        .filter(|s| s.is_finite() && *s > 0.0)
        .map_or(HEARTBEAT, std::time::Duration::from_secs_f64)
}

/// Start a heartbeat for `msg` (the line reads `  {msg}: still running, {t} s`).
pub fn heartbeat(msg: &str) -> Heartbeat {
    beat(msg, || "still running".to_string())
}

/// A heartbeat whose line reads `  {msg}: {detail()}, {t} s`.
fn beat(msg: &str, detail: impl Fn() -> String + Send + 'static) -> Heartbeat {
    if quiet() {
        return Heartbeat {
            stop: None,
            thread: None,
        };
    }
    let (tx, rx) = std::sync::mpsc::channel::<()>();
    let msg = msg.to_string();
    let t0 = std::time::Instant::now();
    // Without a thread to spare (a tight address-space limit) the stage runs without the
    // heartbeat rather than fail.
    let thread = std::thread::Builder::new()
        .spawn(move || {
            let every = interval();
            while let Err(std::sync::mpsc::RecvTimeoutError::Timeout) = rx.recv_timeout(every) {
                if !quiet() {
                    eprintln!("  {msg}: {}, {:.0} s", detail(), t0.elapsed().as_secs_f64());
                }
            }
        })
        .ok();
    Heartbeat {
        stop: Some(tx),
        thread,
    }
}

impl Drop for Heartbeat {
    fn drop(&mut self) {
        drop(self.stop.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
