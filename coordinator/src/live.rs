//! `clogsim ps` and `clogsim watch`: finding the simulations running on this machine and
//! following one live, through the observables service every run publishes
//! (docs/PROTOCOL.md "Observables"). An observer only reads: it cannot slow a run down.

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use protocol::discovery::{list_runs, list_runs_with_clocks};
use protocol::observables::{CAPSULE_COLUMNS, CapsuleColumn, ObservablesHeader, RunPhase};
use protocol::services::{ServiceError, Side, make_node, observables_service};

use crate::run::peer::process_alive;

/// Why `ps` or `watch` could not do its job.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// iceoryx2 services or ports.
    #[error(transparent)]
    Service(#[from] ServiceError),
    /// No run matched.
    #[error("{0}")]
    NotFound(String),
}

/// A run as seen through its observables: the latest sample, if one came.
pub struct Sighting {
    /// Run id.
    pub run_id: u64,
    /// The latest header and per-capsule rows.
    pub latest: Option<(ObservablesHeader, Vec<f64>)>,
    /// The clock of its clog criterion (`free-flow`, `flow`: the unit of τ), from its
    /// observables service; `None` without a criterion or from a clogsim that did not say.
    pub clock: Option<String>,
}

impl Sighting {
    /// Whether the publishing coordinator still exists (unknown before the first sample).
    pub fn alive(&self) -> bool {
        self.latest
            .as_ref()
            .is_none_or(|(h, _)| process_alive(h.pid))
    }
}

/// A subscriber of a run's observables.
pub type ObservablesSubscriber = Subscriber<ipc::Service, [f64], ObservablesHeader>;

/// Subscribes to the observables of run `run_id`.
pub fn subscribe(
    node: &Node<ipc::Service>,
    run_id: u64,
) -> Result<ObservablesSubscriber, LiveError> {
    let service = observables_service(node, run_id, Side::Open)?;
    service.subscriber_builder().create().map_err(|e| {
        LiveError::Service(ServiceError::iceoryx(
            format!("clogsim/{run_id:016x}/observables"),
            "create subscriber",
            e,
        ))
    })
}

/// Takes every waiting sample; returns the newest.
fn newest(sub: &ObservablesSubscriber) -> Result<Option<(ObservablesHeader, Vec<f64>)>, LiveError> {
    let mut latest = None;
    loop {
        let sample = sub
            .receive()
            .map_err(|e| LiveError::Service(ServiceError::iceoryx("observables", "receive", e)))?;
        let Some(sample) = sample else {
            return Ok(latest);
        };
        latest = Some((*sample.user_header(), sample.payload().to_vec()));
    }
}

/// Every run with an observables service on this machine, with its latest sample (waiting up
/// to `wait` for runs that have not answered yet). Services left by crashed runs are cleaned
/// up first.
pub fn find_runs(wait: Duration) -> Result<Vec<Sighting>, LiveError> {
    let node = make_node::<ipc::Service>(&format!("clogsim-observer-{}", std::process::id()))?;
    node.try_cleanup_dead_nodes();
    let mut subs = Vec::new();
    for (id, clock) in list_runs_with_clocks::<ipc::Service>()? {
        // A run may end between listing and opening: skip it.
        if let Ok(s) = subscribe(&node, id) {
            subs.push((id, clock, s, None));
        }
    }
    let deadline = Instant::now() + wait;
    loop {
        for (_, _, sub, latest) in subs.iter_mut() {
            if let Some(s) = newest(sub)? {
                *latest = Some(s);
            }
        }
        if subs.iter().all(|(_, _, _, l)| l.is_some()) || Instant::now() >= deadline {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    Ok(subs
        .into_iter()
        .map(|(run_id, clock, _, latest)| Sighting {
            run_id,
            latest,
            clock,
        })
        .collect())
}

/// Waits up to `timeout` for a run of scene `scene` to appear on this machine and subscribes
/// to its observables; returns its id, the subscriber and the first sample's header. Every run
/// listed is subscribed to at once, so other runs beside it cost nothing.
pub fn subscribe_by_scene(
    node: &Node<ipc::Service>,
    scene: &str,
    timeout: Duration,
) -> Result<Option<(u64, ObservablesSubscriber, ObservablesHeader)>, LiveError> {
    let t = Instant::now();
    let mut subs: Vec<(u64, Option<ObservablesSubscriber>)> = Vec::new();
    while t.elapsed() < timeout {
        for id in list_runs::<ipc::Service>()? {
            if subs.iter().all(|(k, _)| *k != id) {
                subs.push((id, subscribe(node, id).ok()));
            }
        }
        for (id, slot) in subs.iter_mut() {
            let Some(sub) = slot.as_ref() else { continue };
            let Ok(Some(sample)) = sub.receive() else {
                continue;
            };
            let h = *sample.user_header();
            drop(sample);
            if h.scene_name() == scene {
                if let Some(sub) = slot.take() {
                    return Ok(Some((*id, sub, h)));
                }
            }
            *slot = None; // another scene's run
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(None)
}

/// One line about a run: step and limit, speed, ETA, phase and clog state, N(t), τ on
/// `clock` (the run's clog clock, if known), health.
pub fn describe(h: &ObservablesHeader, clock: Option<&str>) -> String {
    let mut line = progress(h);
    line += &format!("  {}", state_of(h));
    line += &counts_and_health(h, clock);
    line
}

/// Step and limit, speed and ETA.
fn progress(h: &ObservablesHeader) -> String {
    let mut line = format!(
        "step {}/{} ({:.1} %)",
        h.header.step,
        h.total_steps,
        100.0 * h.header.step as f64 / h.total_steps.max(1) as f64
    );
    if h.steps_per_second.is_finite() && h.steps_per_second > 0.0 {
        let eta = h.total_steps.saturating_sub(h.header.step) as f64 / h.steps_per_second;
        line += &format!(", {:.0} steps/s, ETA {}", h.steps_per_second, hms(eta));
    }
    line
}

/// The run phase, and for a capsule run its clog state (`running, undecided (blocked)`).
fn state_of(h: &ObservablesHeader) -> String {
    let phase = h.run_phase().map_or("?", |p| p.name());
    if h.initial_capsules == 0 {
        return phase.to_owned();
    }
    let clog = h.clog_code().map_or("?", |c| c.name());
    let blocked = if h.blocked == 1 { " (blocked)" } else { "" };
    format!("{phase}, {clog}{blocked}")
}

/// N(t), capsules present, flow-throughs (with the clock they are counted on, if known),
/// health and flow rate, each after two spaces (empty for a pure-fluid run before its flow
/// rate is known).
fn counts_and_health(h: &ObservablesHeader, clock: Option<&str>) -> String {
    let mut line = String::new();
    if h.initial_capsules > 0 {
        line += &format!(
            "  N = {}/{}  present {}",
            h.escapees, h.initial_capsules, h.present
        );
        if h.flow_throughs.is_finite() {
            let clock = clock.map_or_else(String::new, |c| format!(" {c}"));
            line += &format!(
                "  τ = {:.2} t_c{clock} (still {:.2})",
                h.flow_throughs, h.since_progress
            );
        }
        if h.max_volume_drift.is_finite() {
            line += &format!("  ΔV/V₀ ≤ {:.1e}", h.max_volume_drift);
        }
        if h.min_gap.is_finite() {
            line += &format!("  gap ≥ {:.2}", h.min_gap);
        }
    }
    if h.flow_rate.is_finite() {
        line += &format!("  Q = {:.4e}", h.flow_rate);
    }
    line
}

fn hms(seconds: f64) -> String {
    let s = seconds.max(0.0).round() as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

/// The per-capsule table of a sample: index, centroid, velocity z, D, ΔV/V₀ (present ones).
pub fn capsule_table(h: &ObservablesHeader, rows: &[f64]) -> String {
    let columns = (h.columns as usize).max(1);
    let mut out = String::from("capsule       x        y        z     u_z         D     ΔV/V₀\n");
    for (k, row) in rows.chunks(columns).enumerate() {
        if columns < CAPSULE_COLUMNS || row[CapsuleColumn::CentroidZ as usize].is_nan() {
            continue;
        }
        let c = |col: CapsuleColumn| row[col as usize];
        out += &format!(
            "{k:>7} {:>8.3} {:>8.3} {:>8.3} {:>9.2e} {:>8.4} {:>9.1e}\n",
            c(CapsuleColumn::CentroidX),
            c(CapsuleColumn::CentroidY),
            c(CapsuleColumn::CentroidZ),
            c(CapsuleColumn::VelocityZ),
            c(CapsuleColumn::TaylorDeformation),
            c(CapsuleColumn::VolumeDrift),
        );
    }
    out
}

/// `clogsim ps`: prints the running simulations, one per line.
pub fn print_runs(wait: Duration) -> Result<(), LiveError> {
    print!("{}", format_runs(&find_runs(wait)?, wait));
    Ok(())
}

/// The table `clogsim ps` prints: one line per live run (header first), and a note on the
/// finished runs whose services are still listed.
pub fn format_runs(runs: &[Sighting], wait: Duration) -> String {
    let (alive, gone): (Vec<&Sighting>, Vec<&Sighting>) = runs.iter().partition(|r| r.alive());
    let mut out = String::new();
    if alive.is_empty() {
        out += "no clogsim simulation is running on this machine\n";
    } else {
        out += &format!(
            "{:<16}  {:<28}  {:>8}  {:<28}  STATUS\n",
            "RUN", "SCENE", "PID", "STATE"
        );
    }
    for r in &alive {
        out += &match &r.latest {
            Some((h, _)) => format!(
                "{:016x}  {:<28}  {:>8}  {:<28}  {}{}\n",
                r.run_id,
                h.scene_name(),
                h.pid,
                state_of(h),
                progress(h),
                counts_and_health(h, r.clock.as_deref())
            ),
            None => format!(
                "{:016x}  {:<28}  {:>8}  {:<28}  no sample within {:.1} s\n",
                r.run_id,
                "?",
                "?",
                "starting?",
                wait.as_secs_f64()
            ),
        };
    }
    if !gone.is_empty() {
        out += &format!(
            "({} finished run(s) whose services are still listed are not shown)\n",
            gone.len()
        );
    }
    out
}

/// Picks the run `which` names among the live ones — a run id prefix or a scene name, else the
/// beginning of a scene name; without `which`, the only one.
fn pick<'a>(runs: &'a [Sighting], which: Option<&str>) -> Result<&'a Sighting, LiveError> {
    let alive: Vec<&Sighting> = runs.iter().filter(|r| r.alive()).collect();
    let list = || {
        alive
            .iter()
            .map(|r| {
                let name = r
                    .latest
                    .as_ref()
                    .map_or_else(|| "?".into(), |(h, _)| h.scene_name());
                format!("  {:016x}  {name}", r.run_id)
            })
            .collect::<Vec<_>>()
            .join("\n")
    };
    let chosen: Vec<&&Sighting> = match which {
        None => alive.iter().collect(),
        Some(w) => {
            let name = |r: &Sighting| r.latest.as_ref().map(|(h, _)| h.scene_name());
            let named: Vec<&&Sighting> = alive
                .iter()
                .filter(|r| {
                    format!("{:016x}", r.run_id).starts_with(&w.to_ascii_lowercase())
                        || name(r).is_some_and(|n| n == w)
                })
                .collect();
            if named.is_empty() {
                // The beginning of a scene name: `paper-d1.25` for `paper-d1.25-ca0.001-seed1`.
                alive
                    .iter()
                    .filter(|r| name(r).is_some_and(|n| n.starts_with(w)))
                    .collect()
            } else {
                named
            }
        }
    };
    match (chosen.as_slice(), which) {
        ([one], _) => Ok(one),
        ([], _) if alive.is_empty() => Err(LiveError::NotFound(
            "no clogsim simulation is running on this machine (start one with `clogsim run SCENE`)"
                .into(),
        )),
        ([], Some(w)) => Err(LiveError::NotFound(format!(
            "no running simulation matches `{w}`; running:\n{}",
            list()
        ))),
        (_, _) => Err(LiveError::NotFound(format!(
            "several simulations are running or match: name one (run id prefix or scene name):\n{}",
            list()
        ))),
    }
}

/// `clogsim watch`: without `which`, lists the running simulations and follows the only one;
/// with it, follows run `which` (see `pick`) until it ends, one status line per
/// sample (redrawn in place on a terminal); with `once`, prints the latest sample and its
/// capsule table and returns.
pub fn watch(which: Option<&str>, once: bool, wait: Duration) -> Result<(), LiveError> {
    // A named run may not have handed over its first sample yet (a loaded machine): look again
    // until `wait` has passed.
    let deadline = Instant::now() + wait;
    // The run, and the clock of its clog criterion as the listing gave it.
    let (run_id, clock) = loop {
        let runs = find_runs(Duration::from_millis(500))?;
        if which.is_none() {
            if !once {
                // Without a run named: the list first, then the run if it is the only one.
                print!("{}", format_runs(&runs, Duration::from_millis(500)));
            }
            let r = pick(&runs, None)?;
            break (r.run_id, r.clock.clone());
        }
        match pick(&runs, which) {
            Ok(r) => break (r.run_id, r.clock.clone()),
            Err(_) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(200)),
            Err(e) => return Err(e),
        }
    };
    let node = make_node::<ipc::Service>(&format!("clogsim-watch-{}", std::process::id()))?;
    let sub = subscribe(&node, run_id)?;
    let tty = std::io::stderr().is_terminal();
    let started = Instant::now();
    let mut last_heard = Instant::now();
    let mut pid = None;
    loop {
        if let Some((h, rows)) = newest(&sub)? {
            last_heard = Instant::now();
            pid = Some(h.pid);
            let line = format!(
                "{:016x} {}: {}",
                run_id,
                h.scene_name(),
                describe(&h, clock.as_deref())
            );
            if once {
                println!("{line}");
                if h.initial_capsules > 0 {
                    print!("{}", capsule_table(&h, &rows));
                }
                return Ok(());
            }
            let ended = h
                .run_phase()
                .is_some_and(|p| !matches!(p, RunPhase::Starting | RunPhase::Running));
            if tty {
                eprint!("\r\x1b[2K{line}");
                if ended {
                    eprintln!();
                }
                let _ = std::io::stderr().flush();
            } else {
                println!("{line}");
            }
            if ended {
                return Ok(());
            }
        }
        if pid.is_none() && started.elapsed() > wait {
            return Err(LiveError::NotFound(format!(
                "run {run_id:016x} published nothing within {:.1} s",
                wait.as_secs_f64()
            )));
        }
        if let Some(p) = pid
            && !process_alive(p)
            && last_heard.elapsed() > Duration::from_secs(2)
        {
            if tty {
                eprintln!();
            }
            println!("run {run_id:016x}: its coordinator (pid {p}) is gone");
            return Ok(());
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::observables::ClogCode;

    fn running_capsule_run() -> ObservablesHeader {
        let mut h = ObservablesHeader::new(0xabc, "paper", std::process::id(), 3_000_000);
        h.header.step = 104_000;
        h.phase = RunPhase::Running as u32;
        h.clog = ClogCode::Undecided as u32;
        h.blocked = 1;
        h.initial_capsules = 38;
        h.present = 36;
        h.escapees = 2;
        h.steps_per_second = 68.0;
        h.min_gap = 0.72;
        h.flow_throughs = 2.97;
        h.since_progress = 0.02;
        h
    }

    #[test]
    fn ps_names_the_state_once_in_its_own_column() {
        let h = running_capsule_run();
        let table = format_runs(
            &[Sighting {
                run_id: 0xabc,
                latest: Some((h, Vec::new())),
                clock: Some("free-flow".into()),
            }],
            Duration::from_millis(1),
        );
        let row = table.lines().nth(1).expect("one row under the header");
        assert_eq!(row.matches("undecided").count(), 1, "{table}");
        assert!(row.contains("running, undecided (blocked)"), "{table}");
        assert!(
            row.contains("step 104000/3000000") && row.contains("N = 2/38  present 36"),
            "{table}"
        );
        assert!(
            row.contains("τ = 2.97 t_c free-flow (still 0.02)"),
            "{table}"
        );
        // The STATUS column starts where the header says.
        let status_at = table.find("STATUS").expect("header");
        assert!(row[status_at..].starts_with("step "), "{table}");
    }

    #[test]
    fn watch_line_has_progress_state_and_counts_in_that_order() {
        let line = describe(&running_capsule_run(), Some("flow"));
        let at = |s: &str| {
            line.find(s)
                .unwrap_or_else(|| panic!("{s} missing in {line}"))
        };
        assert!(at("step 104000") < at("running, undecided (blocked)"));
        assert!(at("running, undecided") < at("N = 2/38"));
        assert!(at("N = 2/38") < at("τ = 2.97 t_c flow (still 0.02)"));
        assert!(at("τ = 2.97") < at("gap ≥ 0.72"));
        // A run that did not say which clock: τ without one.
        let unknown = describe(&running_capsule_run(), None);
        assert!(unknown.contains("τ = 2.97 t_c (still 0.02)"), "{unknown}");
        assert_eq!(line.matches("undecided").count(), 1, "{line}");
    }

    #[test]
    fn a_run_is_picked_by_id_prefix_scene_name_or_the_beginning_of_one() {
        let run = |id: u64, name: &str| Sighting {
            run_id: id,
            latest: Some((
                ObservablesHeader::new(id, name, std::process::id(), 10),
                Vec::new(),
            )),
            clock: None,
        };
        let runs = [
            run(0xaa00, "paper-d1.25-ca0.001-seed1"),
            run(0xbb00, "paper-d3.25-ca0.1-seed1"),
            run(0xcc00, "paper"),
        ];
        // The id of the run picked by `which`, or the error.
        let picked = |which: &str| pick(&runs, Some(which)).map(|r| r.run_id);
        assert_eq!(picked("paper-d1.25").ok(), Some(0xaa00));
        assert_eq!(picked("paper-d3.25-ca0.1-seed1").ok(), Some(0xbb00));
        // A whole name wins over longer names it begins.
        assert_eq!(picked("paper").ok(), Some(0xcc00));
        assert_eq!(picked("000000000000BB").ok(), Some(0xbb00));
        let e = picked("paper-d").expect_err("two match").to_string();
        assert!(e.contains("several"), "{e}");
        let e = picked("demo").expect_err("none").to_string();
        assert!(e.contains("no running simulation matches `demo`"), "{e}");
    }
}
