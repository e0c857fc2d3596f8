//! `clogsim`: the command line of the clogsim co-simulation.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use coordinator::run::{Role, RunOptions, RunSummary, default_out_dir, resume_run, run_scene};
use protocol::scene::load_scene;

/// Soft capsules through a microfluidic constriction: lattice Boltzmann fluid and FEM membranes
/// as separate processes coupled through iceoryx2 shared memory.
#[derive(Parser, Debug)]
#[command(name = "clogsim", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

/// How `run` and `resume` run the participants.
#[derive(clap::Args, Debug)]
struct HowToRun {
    /// Run the participants as threads of this process (iceoryx2 local services).
    #[arg(long)]
    in_process: bool,
    /// Compute threads per participant (0 = all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Keep running after the clog state is decided (evacuated or clogged), up to run.steps.
    #[arg(long)]
    run_on: bool,
    /// Do not start this participant: print its command line and wait for the one you start
    /// yourself, e.g. in another terminal (`fluid` or `membrane`; repeatable).
    #[arg(long, value_enum)]
    attach: Vec<AttachRole>,
    /// Seconds to wait for the `hello` of a participant started by hand.
    #[arg(long, default_value_t = 600.0)]
    attach_timeout: f64,
}

impl HowToRun {
    fn options(&self, out_dir: PathBuf) -> RunOptions {
        RunOptions {
            out_dir,
            in_process: self.in_process,
            threads: self.threads,
            quiet: self.quiet,
            run_on: self.run_on,
            attach: self
                .attach
                .iter()
                .map(|a| match a {
                    AttachRole::Fluid => Role::Fluid,
                    AttachRole::Membrane => Role::Membrane,
                })
                .collect(),
            attach_timeout: std::time::Duration::from_secs_f64(self.attach_timeout.max(1.0)),
        }
    }
}

/// A participant to start by hand (`--attach`).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum AttachRole {
    /// The fluid participant.
    Fluid,
    /// The membrane participant.
    Membrane,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Validate a scene and print its derived numbers (Re, γ̇, κ_s ↔ Ca, speeds, lattice, memory).
    Check {
        /// Scene file (TOML), e.g. cases/duct-flow.toml.
        case: PathBuf,
        /// Override a scene field: --set fluid.tau=0.8 (repeatable).
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
        /// Also print the effective scene (after overrides) as TOML.
        #[arg(long)]
        print_scene: bool,
    },
    /// Run a scene: start the participants, step them, write DIR/results.h5 (+ results.xmf).
    Run {
        /// Scene file (TOML).
        case: PathBuf,
        /// Output directory (default: `run.output` of the scene, or `out/<scene name>`).
        #[arg(
            long,
            help = "Output directory (default: run.output of the scene, or out/<scene name>)"
        )]
        out: Option<PathBuf>,
        /// Override a scene field: --set run.steps=1000 (repeatable).
        #[arg(long = "set", value_name = "PATH=VALUE")]
        set: Vec<String>,
        #[command(flatten)]
        how: HowToRun,
    },
    /// Continue an interrupted or checkpointed run from DIR/checkpoint/ (bit-identical to a
    /// run that was never stopped); appends to DIR/results.h5.
    Resume {
        /// The run's output directory.
        dir: PathBuf,
        /// New step limit (default: the scene's run.steps).
        #[arg(long)]
        steps: Option<u64>,
        #[command(flatten)]
        how: HowToRun,
    },
    /// List the simulations running on this machine (run id, scene, step, state, pid), found
    /// through their live observables services.
    Ps {
        /// Seconds to wait for each run's latest sample.
        #[arg(long, default_value_t = 2.0)]
        wait: f64,
    },
    /// Follow a running simulation live in the terminal: step, speed, ETA, N(t), clog state,
    /// health. Without RUN, lists the running ones (and follows it if there is only one).
    Watch {
        /// Run id (or a unique prefix of it) or scene name, as `clogsim ps` shows.
        run: Option<String>,
        /// Print the latest sample (with the per-capsule table) and exit.
        #[arg(long)]
        once: bool,
        /// Seconds to wait for the first sample.
        #[arg(long, default_value_t = 5.0)]
        wait: f64,
    },
    /// Validation reports.
    Report {
        #[command(subcommand)]
        which: ReportCmd,
    },
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        which: BenchCmd,
    },
    /// Draw the figures of a capsule run from its results.h5 as PNG files: escapees.png (N(t))
    /// and top-view.png (the x–z plane at K moments); prints one line per PNG written.
    Plot {
        /// The run's results.h5, or the output directory that holds it.
        results: PathBuf,
        /// Directory for the PNGs (default: the directory of the results file).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Number of top-view panels, spread evenly over the meshes written (first and last
        /// included).
        #[arg(long, default_value_t = 4)]
        moments: usize,
    },
    /// The results of many runs together, as the paper reports them: state-diagram.png (the
    /// clog state over D/d and Ca), evacuation-time.png (T_evac against D/d and Ca, fitted power
    /// laws beside the paper's exponents), escapee-curves.png (every N(t)) and diagram.csv;
    /// prints the table of runs and the fits.
    Diagram {
        /// The runs' results.h5 files, or the output directories that hold them.
        #[arg(required = true)]
        results: Vec<PathBuf>,
        /// Directory for the figures and the table.
        #[arg(long, default_value = "out/diagram")]
        out: PathBuf,
    },
    /// Replay the clog criterion (docs/CLOGGING.md) on the records of a results file — also of
    /// a running simulation — with the scene's criterion or another window, progress threshold
    /// or set of watched capsules; prints the state each would have decided, and when.
    Decide {
        /// The run's results.h5, or the output directory that holds it.
        results: PathBuf,
        /// Clog window(s) in flow-through times of the opening, comma-separated (default: the
        /// scene's run.clog.window); one verdict per value.
        #[arg(long, value_delimiter = ',')]
        window: Vec<f64>,
        /// Blockage threshold in t_c (default: the scene's run.clog.blockage; at most the window).
        #[arg(long)]
        blockage: Option<f64>,
        /// Advance along z, in capsule diameters, that counts as progress (default: the scene's).
        #[arg(long)]
        progress: Option<f64>,
        /// Capsules watched for progress (default: the scene's run.clog.watch).
        #[arg(long, value_enum)]
        watch: Option<WatchArg>,
        /// Depth of the entrance zone in capsule diameters (default: the scene's).
        #[arg(long)]
        entrance_depth: Option<f64>,
        /// The flow rate of the clock t_c = V_c/Q: `free-flow` (the highest so far) or `flow`
        /// (each record's); default: the clock the run counted on.
        #[arg(long, value_enum)]
        clock: Option<ClockArg>,
    },
}

/// `--clock` of `clogsim decide` (run.clog.clock).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum ClockArg {
    /// t_c at the highest flow rate so far (the free opening).
    FreeFlow,
    /// t_c at each record's flow rate.
    Flow,
}

/// `--watch` of `clogsim decide` (run.clog.watch).
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum WatchArg {
    /// The capsules in front of the opening (every capsule upstream while none is there).
    Entrance,
    /// Every capsule upstream of the exit.
    Upstream,
    /// The capsules in front of the opening and in line with it: centroid x within a radius
    /// of the opening's x range (every capsule upstream while none is there).
    Opening,
}

#[derive(Subcommand, Debug)]
enum ReportCmd {
    /// Duct flow against the analytic series: error, steps, wall time and MLUPS over resolution
    /// (×1, ×2, ×4 of 50×15) for BGK and TRT; writes CSV and PNG.
    Duct {
        /// Directory for duct-flow.csv and duct-flow.png.
        #[arg(long, default_value = "reports")]
        out: PathBuf,
        /// Refinement factors of the 50×15 cross-section.
        #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
        refinements: Vec<usize>,
        /// Compute threads (0 = all cores).
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
    /// The paper's scene (38 capsules) on stiff and extreme settings — Ca = 0.001, Ca = 0.1 at
    /// D/d = 1.25, D/d = 1.0, capsules packed at the minimum gap — with the health figures
    /// (volume drift, minimum gap, NaN check) or the diagnosis; writes stability.{txt,csv}.
    Stability {
        /// Directory for the report files.
        #[arg(long, default_value = "reports")]
        out: PathBuf,
        /// Steps per case.
        #[arg(long, default_value_t = 30_000)]
        steps: u64,
        /// Body force in units of the paper's 2.22e-6 (10: the squeeze within 3·10⁴ steps).
        #[arg(long, default_value_t = 10.0)]
        force_factor: f64,
        /// Steps between status (and health) records.
        #[arg(long, default_value_t = 500)]
        status_interval: u64,
        /// Only these cases (stiff, soft-narrow, opening-one-d, packed-min-gap, stiff-paper-force,
        /// stiff-repulsion-1e-3, soft-narrow-1e-3, opening-one-d-1e-3, packed-min-gap-1e-3).
        #[arg(long, value_delimiter = ',')]
        cases: Vec<String>,
        /// Directory for each case's run output (kept).
        #[arg(long, default_value = "out/stability")]
        runs: PathBuf,
        /// Threads per participant (0 = all cores).
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
    /// One neo-Hookean capsule in simple shear: steady Taylor deformation D against the
    /// references of SPEC.md §5 for each Ca_E and resolution (capsule radius, mesh level), with
    /// the wall time of each run; writes capsule-shear.{csv,txt,png}.
    Shear {
        /// Directory for the report files.
        #[arg(long, default_value = "reports")]
        out: PathBuf,
        /// Resolutions as radius:level pairs, coarsest first.
        #[arg(long, value_delimiter = ',', default_value = "4:3,6:3,8:4")]
        resolutions: Vec<String>,
        /// Capillary numbers Ca_E = μγ̇r/E_s (E_s = 3κ_s).
        #[arg(long, value_delimiter = ',', default_value = "0.025,0.05,0.1,0.2")]
        ca: Vec<f64>,
        /// Reynolds number γ̇r²/ν.
        #[arg(long, default_value_t = 0.1)]
        reynolds: f64,
        /// Strain γ̇t to simulate.
        #[arg(long, default_value_t = 6.0)]
        strain: f64,
        /// Cubic box edge over r (walls bound y; x and z periodic).
        #[arg(long, default_value_t = 8.0)]
        box_over_radius: f64,
        /// B = κ_b/(κ_s r²).
        #[arg(long, default_value_t = 0.0)]
        bending_ratio: f64,
        /// Where each case's results.h5 goes (one folder per case).
        #[arg(long, default_value = "out/capsule-shear")]
        runs: PathBuf,
        /// Compute threads per participant (0 = all cores).
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
}

#[derive(Subcommand, Debug)]
enum BenchCmd {
    /// Cost of live observers: the paper scene with no observer, a stuck one (never reads) and
    /// a reading one, alternated; ms/step, ratios, and whether the results stay bit-identical.
    Observer {
        /// Steps per run.
        #[arg(long, default_value_t = 300)]
        steps: u64,
        /// Runs per mode (alternated).
        #[arg(long, default_value_t = 3)]
        repeats: usize,
        /// Steps between observables samples.
        #[arg(long, default_value_t = 10)]
        interval: u64,
        /// Threads per participant (0 = all cores).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Time per step of the coupled paper channel with 38 capsules, participants as processes
    /// and in-process side by side, split into LBM / IBM / membrane / exchange.
    Coupled {
        /// Steps per run.
        #[arg(long, default_value_t = 200)]
        steps: u64,
        /// Runs per mode (alternated).
        #[arg(long, default_value_t = 3)]
        repeats: usize,
        /// Threads per participant (0 = all cores).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// MLUPS of the fluid on the paper channel and a 128³ box, 1 and all threads, beside the
    /// STREAM bandwidth and the copy ceiling measured in the same run.
    Fluid {
        /// Repeats per configuration.
        #[arg(long, default_value_t = 5)]
        repeats: usize,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Time of all membrane forces of the paper's 38 capsules (strain, volume, bending,
    /// repulsion) on 1 and all threads, with ns per triangle.
    Membrane {
        /// Repeats (each 10 evaluations).
        #[arg(long, default_value_t = 7)]
        repeats: usize,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Contact friction μ at the repulsion's contacts (`[capsules.friction]`, beyond the
        /// paper): its cost is then part of the repulsion column. Default: none (the paper).
        #[arg(long)]
        friction: Option<f64>,
    },
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("CLOGSIM_LOG")
                .unwrap_or_else(|_| "info".into()),
        )
        .init();
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    match dispatch(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("clogsim: error: {}", error_chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// The error and its causes, each cause added only if the text so far does not already say it.
fn error_chain(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let t = cause.to_string();
        if !text.contains(&t) {
            if !text.is_empty() {
                text.push_str(": ");
            }
            text.push_str(&t);
        }
    }
    text
}

fn all_threads() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

fn dispatch(cli: Cli) -> Result<()> {
    match cli.command {
        Cmd::Check {
            case,
            set,
            print_scene,
        } => {
            let scene = load_scene(&case, &set)?;
            print!(
                "{}",
                coordinator::check::describe_scene(&case.display().to_string(), &scene)
            );
            if print_scene {
                println!(
                    "\n# effective scene\n{}",
                    protocol::scene::scene_to_toml(&scene)
                );
            }
            Ok(())
        }
        Cmd::Run {
            case,
            out,
            set,
            how,
        } => {
            let scene = load_scene(&case, &set)?;
            let out_dir = out.unwrap_or_else(|| default_out_dir(&scene));
            let opts = how.options(out_dir.clone());
            coordinator::run::interrupt::install_handler();
            let summary = run_scene(&scene, &opts).with_context(|| failed_run(&case, &out_dir))?;
            print_summary(&summary, &out_dir);
            Ok(())
        }
        Cmd::Ps { wait } => {
            coordinator::live::print_runs(std::time::Duration::from_secs_f64(wait.max(0.0)))?;
            Ok(())
        }
        Cmd::Watch { run, once, wait } => {
            coordinator::live::watch(
                run.as_deref(),
                once,
                std::time::Duration::from_secs_f64(wait.max(0.0)),
            )?;
            Ok(())
        }
        Cmd::Resume { dir, steps, how } => {
            let opts = how.options(dir.clone());
            coordinator::run::interrupt::install_handler();
            let summary = resume_run(&opts, steps).with_context(|| failed_run(&dir, &dir))?;
            print_summary(&summary, &dir);
            Ok(())
        }
        Cmd::Report {
            which:
                ReportCmd::Duct {
                    out,
                    refinements,
                    threads,
                },
        } => duct_command(
            &out,
            refinements,
            if threads == 0 { all_threads() } else { threads },
        ),
        Cmd::Report {
            which:
                ReportCmd::Stability {
                    out,
                    steps,
                    force_factor,
                    status_interval,
                    cases,
                    runs,
                    threads,
                },
        } => {
            use coordinator::report::stability::{
                STABILITY_HEADER, StabilityOptions, default_cases, format_stability_row,
                stability_csv, stability_report,
            };
            let all = default_cases();
            let chosen: Vec<_> = if cases.is_empty() {
                all
            } else {
                for c in &cases {
                    if !all.iter().any(|a| a.name == c) {
                        anyhow::bail!(
                            "--cases: unknown case `{c}` (known: {})",
                            all.iter().map(|a| a.name).collect::<Vec<_>>().join(", ")
                        );
                    }
                }
                all.into_iter()
                    .filter(|a| cases.iter().any(|c| c == a.name))
                    .collect()
            };
            let opts = StabilityOptions {
                steps: steps.max(1),
                force_factor,
                status_interval,
                threads,
                runs_dir: runs,
            };
            println!("{STABILITY_HEADER}");
            let rows =
                stability_report(&chosen, &opts, |r| println!("{}", format_stability_row(r)))
                    .map_err(anyhow::Error::msg)?;
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let mut txt = format!(
                "clogsim report stability --steps {} --force-factor {} --status-interval {}\npaper scene 300×50×15, 38 capsules (r = 4, 642 nodes), seed 1; f/f₀ = body force over the paper's 2.22e-6\n{STABILITY_HEADER}\n",
                opts.steps, opts.force_factor, opts.status_interval
            );
            for r in &rows {
                txt += &format_stability_row(r);
                txt.push('\n');
            }
            let txt_path = out.join("stability.txt");
            std::fs::write(&txt_path, txt)
                .with_context(|| format!("writing {}", txt_path.display()))?;
            let csv_path = out.join("stability.csv");
            std::fs::write(&csv_path, stability_csv(&rows))
                .with_context(|| format!("writing {}", csv_path.display()))?;
            println!("wrote {} and {}", txt_path.display(), csv_path.display());
            Ok(())
        }
        Cmd::Report {
            which:
                ReportCmd::Shear {
                    out,
                    resolutions,
                    ca,
                    reynolds,
                    strain,
                    box_over_radius,
                    bending_ratio,
                    runs,
                    threads,
                },
        } => {
            use coordinator::report::shear::{
                ShearOptions, TABLE_HEADER, format_shear_table, shear_report, write_shear_csv,
            };
            let mut pairs = Vec::new();
            for r in &resolutions {
                let parsed = r.split_once(':').and_then(|(a, b)| {
                    Some((a.trim().parse::<f64>().ok()?, b.trim().parse::<u32>().ok()?))
                });
                match parsed {
                    Some(p) if p.0 > 0.0 && p.1 <= 6 => pairs.push(p),
                    _ => anyhow::bail!(
                        "--resolutions: `{r}` is not radius:level (e.g. 4:3, radius > 0, level 0–6)"
                    ),
                }
            }
            println!("{TABLE_HEADER}");
            let (results, failures) = shear_report(&ShearOptions {
                resolutions: pairs,
                capillary_numbers: ca,
                reynolds,
                strain,
                box_over_radius,
                bending_ratio,
                threads,
                runs_dir: runs,
            })?;
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let csv = out.join("capsule-shear.csv");
            let txt = out.join("capsule-shear.txt");
            let png = out.join("capsule-shear.png");
            write_shear_csv(&csv, &results)?;
            let mut table = format_shear_table(&results);
            for f in &failures {
                table.push_str(&format!("failed: {f}\n"));
            }
            std::fs::write(&txt, table).with_context(|| format!("writing {}", txt.display()))?;
            coordinator::report::shear_plot::plot_shear(&png, &results)?;
            println!(
                "wrote {}, {} and {}",
                csv.display(),
                txt.display(),
                png.display()
            );
            Ok(())
        }
        Cmd::Bench {
            which:
                BenchCmd::Observer {
                    steps,
                    repeats,
                    interval,
                    threads,
                    json,
                },
        } => {
            let b = coordinator::bench_observer::bench_observer(
                steps.max(1),
                repeats.max(1),
                interval,
                threads,
            )?;
            if json {
                println!("{}", serde_json::to_string_pretty(&b)?);
            } else {
                print!("{}", coordinator::bench_observer::format_observer_bench(&b));
            }
            Ok(())
        }
        Cmd::Bench {
            which:
                BenchCmd::Coupled {
                    steps,
                    repeats,
                    threads,
                    json,
                },
        } => {
            let b =
                coordinator::bench_coupled::bench_coupled(steps.max(1), repeats.max(1), threads)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&b)?);
            } else {
                print!("{}", coordinator::bench_coupled::format_coupled_bench(&b));
            }
            Ok(())
        }
        Cmd::Bench {
            which:
                BenchCmd::Membrane {
                    repeats,
                    json,
                    friction,
                },
        } => {
            let b = coordinator::bench_membrane::bench_membrane(
                repeats.max(1),
                all_threads(),
                friction,
            )?;
            if json {
                println!("{}", serde_json::to_string_pretty(&b)?);
            } else {
                print!("{}", coordinator::bench_membrane::format_membrane_bench(&b));
            }
            Ok(())
        }
        Cmd::Bench {
            which: BenchCmd::Fluid { repeats, json },
        } => {
            let b = coordinator::bench::bench_fluid(repeats.max(1), all_threads())?;
            if json {
                println!("{}", serde_json::to_string_pretty(&b)?);
            } else {
                print!("{}", coordinator::bench::format_fluid_bench(&b));
            }
            Ok(())
        }
        Cmd::Decide {
            results,
            window,
            blockage,
            progress,
            watch,
            entrance_depth,
            clock,
        } => decide(
            &results,
            &window,
            blockage,
            progress,
            watch,
            entrance_depth,
            clock,
        ),
        Cmd::Diagram { results, out } => {
            let diagram = coordinator::diagram::draw_diagram(&results, &out)?;
            print!("{}", diagram.summary());
            for note in &diagram.notes {
                println!("note: {note}");
            }
            for file in &diagram.written {
                println!("{}", file.display());
            }
            Ok(())
        }
        Cmd::Plot {
            results,
            out,
            moments,
        } => {
            let results = coordinator::plot::results_path(&results)?;
            let out_dir = out.unwrap_or_else(|| coordinator::plot::default_out_dir(&results));
            for png in coordinator::plot::plot_results(&results, &out_dir, moments)? {
                println!("{}", png.display());
            }
            Ok(())
        }
    }
}

/// `clogsim decide`: the recorded decision, then one replayed verdict per window.
fn decide(
    results: &std::path::Path,
    windows: &[f64],
    blockage: Option<f64>,
    progress: Option<f64>,
    watch: Option<WatchArg>,
    entrance_depth: Option<f64>,
    clock: Option<ClockArg>,
) -> Result<()> {
    use coordinator::plot::read::Results;
    use protocol::scene::{ClogClock, ClogWatched};
    let results = coordinator::plot::results_path(results)?;
    let file = Results::open(&results)?;
    let outcome = file.clog_outcome()?;
    let mut criterion = file.scene.run.clog.clone();
    if let Some(c) = file.clog_clock()? {
        criterion.clock = c;
    }
    drop(file);
    if let Some(c) = clock {
        criterion.clock = match c {
            ClockArg::FreeFlow => ClogClock::FreeFlow,
            ClockArg::Flow => ClogClock::Flow,
        };
    }
    if let Some(b) = blockage {
        criterion.blockage = b;
    }
    if let Some(p) = progress {
        criterion.progress = p;
    }
    if let Some(w) = watch {
        criterion.watch = match w {
            WatchArg::Entrance => ClogWatched::Entrance,
            WatchArg::Upstream => ClogWatched::Upstream,
            WatchArg::Opening => ClogWatched::Opening,
        };
    }
    if let Some(e) = entrance_depth {
        criterion.entrance_depth = e;
    }
    println!(
        "{}: recorded state {}{}",
        results.display(),
        outcome.state.as_deref().unwrap_or("(none)"),
        outcome
            .reason
            .as_deref()
            .map(|r| format!(" — {r}"))
            .unwrap_or_default()
    );
    let windows = if windows.is_empty() {
        vec![criterion.window]
    } else {
        windows.to_vec()
    };
    let mut last_replay = None;
    for w in windows {
        let mut c = criterion.clone();
        c.window = w;
        if blockage.is_none() {
            c.blockage = c.blockage.min(w);
        }
        let r = coordinator::decide::replay(&results, &c)?;
        let still = r
            .longest_still()
            .map(|(t, s)| {
                format!("; longest stretch without progress {t:.2} t_c (ending at step {s})")
            })
            .unwrap_or_default();
        let clock = match (c.clock, r.watch.peak_flow()) {
            (ClogClock::FreeFlow, Some(peak)) => format!(
                "free-flow clock (t_c = V_c/Q_free = {:.4e} steps)",
                r.watch.opening_volume() / peak
            ),
            (other, _) => format!("{} clock", other.name()),
        };
        println!(
            "{clock}, watch {}, progress {}·d, blockage {} t_c, window {w} t_c: {}{still}",
            match c.watch {
                ClogWatched::Entrance => format!("entrance ({}·d deep)", c.entrance_depth),
                ClogWatched::Upstream => "upstream".into(),
                ClogWatched::Opening => format!(
                    "opening ({}·d deep, in line with the opening)",
                    c.entrance_depth
                ),
            },
            c.progress,
            c.blockage,
            r.verdict()
        );
        last_replay = Some(r);
    }
    // What reset the clock: the same progress records for every window (the window only
    // decides when a stretch without them is long enough).
    if let Some(r) = last_replay {
        let opening = r.watch.opening_x();
        for (start, end, length, by) in r.blockage_endings() {
            println!(
                "  blockage from step {start} to {end} ({length:.2} t_c) ended: {}",
                by.map_or_else(
                    || "(no progress record at its end)".into(),
                    |p| p.describe(opening)
                )
            );
        }
        if let Some((step, by)) = r.last_progress() {
            println!("  last progress at step {step}: {}", by.describe(opening));
        }
    }
    Ok(())
}

/// The context of a failed run: where what was written so far is.
fn failed_run(what: &std::path::Path, out_dir: &std::path::Path) -> String {
    let results = out_dir.join("results.h5");
    if results.is_file() {
        format!(
            "run of {} failed; what was written so far is in {}",
            what.display(),
            results.display()
        )
    } else {
        format!(
            "run of {} failed before any output was written",
            what.display()
        )
    }
}

/// Prints what a run did, draws its figures (capsule runs) and says where everything is.
fn print_summary(summary: &RunSummary, out_dir: &std::path::Path) {
    let mlups = summary.fluid_nodes as f64 * summary.steps as f64
        / summary.compute_seconds.max(1e-12)
        / 1e6;
    println!("run {:016x}: {}", summary.run_id, summary.reason);
    println!(
        "  {} steps in {:.2} s wall ({:.2} s fluid compute, {:.1} MLUPS); last: mass {:.9e}, max|u| {:.4e}, Q {:.6e}",
        summary.steps,
        summary.wall_seconds,
        summary.compute_seconds,
        mlups,
        summary.last.mass,
        summary.last.max_speed,
        summary.last.flow_rate
    );
    println!(
        "  {}",
        summary.split.per_step(summary.steps, summary.wall_seconds)
    );
    if let Some(c) = &summary.clog {
        println!(
            "  state: {} — N = {}/{}{}; {}",
            c.state,
            c.escapees,
            c.capsules,
            c.evacuation_step
                .map_or(String::new(), |t| format!(", T_evac = {t} steps")),
            c.reason
        );
        if let Some(l) = c.late_clearing() {
            println!(
                "  after the decision: the blockage that decided it ended at step {} ({:.2} t_c), so it was transient; N = {}/{} at the end",
                l.end_step, l.flow_throughs, c.escapees, c.capsules
            );
        }
    }
    if let Some(h) = &summary.health {
        println!(
            "  health: max |ΔV|/V₀ = {:.2e}, min gap = {}",
            h.max_volume_drift,
            h.min_gap.map_or_else(
                || "none within the repulsion range".to_owned(),
                |g| format!("{g:.3} Δx")
            )
        );
    }
    println!(
        "  results: {} (fields: {}; summary: {})",
        summary.results.display(),
        out_dir.join("results.xmf").display(),
        out_dir.join(coordinator::run::SUMMARY_NAME).display()
    );
    if let Some(step) = summary.checkpoint_step {
        println!(
            "  checkpoint of step {step} in {}",
            coordinator::run::checkpoint_dir(out_dir).display()
        );
    }
    if summary.interrupted {
        println!(
            "  interrupted: continue with   clogsim resume {}",
            out_dir.display()
        );
    }
    if summary.clog.is_some() {
        match coordinator::plot::plot_results(&summary.results, out_dir, 4) {
            Ok(pngs) => {
                for p in pngs {
                    println!("  plot: {}", p.display());
                }
            }
            Err(e) => tracing::warn!("could not draw the figures: {e}"),
        }
    }
}

fn duct_command(out: &std::path::Path, refinements: Vec<usize>, threads: usize) -> Result<()> {
    use coordinator::report::{
        DuctOptions, duct_report, format_table, plot_error_vs_time, write_csv,
    };
    let opts = DuctOptions {
        refinements,
        threads,
        ..DuctOptions::default()
    };
    let results = duct_report(&opts)?;
    print!("{}", format_table(&results));
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let csv = out.join("duct-flow.csv");
    let png = out.join("duct-flow.png");
    write_csv(&csv, &results)?;
    plot_error_vs_time(&png, &results)?;
    println!("wrote {} and {}", csv.display(), png.display());
    Ok(())
}
