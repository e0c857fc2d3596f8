//! Duct-flow validation report (SPEC.md §5): a fast check at the paper's 50×15 resolution and
//! its first refinement, and the full report (refinements 1, 2, 4) as an ignored test that writes
//! `reports/duct-flow.csv` and `reports/duct-flow.png` at the workspace root:
//!
//! `cargo test --release -p coordinator --test report_duct -- --ignored --nocapture`

use std::path::PathBuf;
use std::time::Instant;

use coordinator::report::{
    DuctCase, DuctOptions, DuctResult, duct_report, format_table, observed_order,
    plot_error_vs_time, run_duct_case, write_csv,
};
use protocol::scene::CollisionModel;

const PNG_MAGIC: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];

fn assert_png(path: &std::path::Path) {
    let bytes = std::fs::read(path).unwrap();
    assert!(
        bytes.len() > 10_000,
        "{} is only {} bytes",
        path.display(),
        bytes.len()
    );
    assert_eq!(bytes[..8], PNG_MAGIC, "{} is not a PNG", path.display());
}

fn find(results: &[DuctResult], k: usize, collision: CollisionModel) -> DuctResult {
    *results
        .iter()
        .find(|r| r.case.refinement == k && r.case.collision == collision)
        .unwrap()
}

/// The paper channel (50×15, τ = 1) and its first refinement (100×30): BGK within 1 % of the
/// series at the paper resolution, TRT far better, BGK second order, and a valid PNG.
#[test]
fn paper_channel_duct_flow_and_figure() {
    let opts = DuctOptions {
        refinements: vec![1, 2],
        threads: 2,
        ..DuctOptions::default()
    };
    let results = duct_report(&opts).unwrap();
    println!("{}", format_table(&results));
    assert_eq!(results.len(), 4);
    assert!(
        results
            .iter()
            .all(|r| r.converged && r.steps < opts.max_steps)
    );

    let bgk = find(&results, 1, CollisionModel::Bgk);
    let trt = find(&results, 1, CollisionModel::Trt);
    assert_eq!(
        (bgk.case.nx, bgk.case.ny, bgk.case.force),
        (50, 15, 2.22e-6)
    );
    assert!(
        bgk.l2_error < 0.01,
        "BGK τ = 1 at 50×15: L2 error {}",
        bgk.l2_error
    );
    // TRT is exact for the parabolic part of the profile; what is left is the O(h²) bulk
    // truncation (measured: 2.6e-4 against BGK's 1.7e-3 at 50×15).
    assert!(
        trt.l2_error < 0.5 * bgk.l2_error,
        "TRT {} vs BGK {}",
        trt.l2_error,
        bgk.l2_error
    );
    assert!(trt.linf_error < bgk.linf_error);
    // The centre-line speed of SPEC.md §1 and the paper's Reynolds number.
    assert!(
        (bgk.centre_speed - 3.7e-4).abs() < 0.1e-4,
        "centre speed {}",
        bgk.centre_speed
    );
    assert!((bgk.reynolds - 0.0999).abs() < 1e-3, "Re {}", bgk.reynolds);
    // Same Re, a quarter of the BGK error at half the spacing (second order).
    let bgk2 = find(&results, 2, CollisionModel::Bgk);
    assert!((bgk2.reynolds - bgk.reynolds).abs() < 1e-12);
    let order = observed_order(&results, CollisionModel::Bgk).unwrap();
    assert!((1.7..2.3).contains(&order), "BGK observed order {order}");
    assert!(
        find(&results, 2, CollisionModel::Trt).l2_error
            < find(&results, 1, CollisionModel::Trt).l2_error
    );
    assert!(
        results
            .iter()
            .all(|r| r.mlups > 0.0 && r.wall_seconds > 0.0)
    );

    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("figs").join("duct.png");
    plot_error_vs_time(&png, &results).unwrap();
    assert_png(&png);
    let csv = dir.path().join("duct.csv");
    write_csv(&csv, &results).unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(text.lines().count(), 1 + results.len());
    assert!(text.starts_with(
        "refinement,nx,ny,collision,tau,force,Re,l2_error,linf_error,steps,wall_s,MLUPS"
    ));
}

/// One z-plane or several: the periodic direction does not change the steady state.
#[test]
fn the_steady_state_does_not_depend_on_the_periodic_length() {
    let case = DuctCase {
        refinement: 1,
        collision: CollisionModel::Bgk,
        nx: 10,
        ny: 3,
        force: 1e-5,
        tau: 0.8,
    };
    let one = run_duct_case(
        &case,
        &DuctOptions {
            nz: 1,
            threads: 1,
            ..DuctOptions::default()
        },
    )
    .unwrap();
    let three = run_duct_case(
        &case,
        &DuctOptions {
            nz: 3,
            threads: 1,
            ..DuctOptions::default()
        },
    )
    .unwrap();
    assert!(one.converged && three.converged);
    assert!(
        (one.l2_error - three.l2_error).abs() < 1e-9,
        "{} vs {}",
        one.l2_error,
        three.l2_error
    );
    assert_eq!(one.steps, three.steps);
}

/// Bad cases and an empty figure are refused with an error, not a panic.
#[test]
fn invalid_input_is_an_error() {
    let mut case = DuctCase::paper(1, CollisionModel::Trt);
    case.tau = 0.5;
    assert!(run_duct_case(&case, &DuctOptions::default()).is_err());
    let dir = tempfile::tempdir().unwrap();
    assert!(plot_error_vs_time(&dir.path().join("empty.png"), &[]).is_err());
}

/// The full report: BGK and TRT at refinements 1, 2, 4 (up to 200×60), written to
/// `reports/duct-flow.csv` and `reports/duct-flow.png` at the workspace root.
#[test]
#[ignore = "full validation report, about a minute in release mode"]
fn full_duct_report() {
    let opts = DuctOptions {
        threads: 2,
        ..DuctOptions::default()
    };
    let start = Instant::now();
    let results = duct_report(&opts).unwrap();
    let total = start.elapsed().as_secs_f64();
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("reports");
    write_csv(&dir.join("duct-flow.csv"), &results).unwrap();
    plot_error_vs_time(&dir.join("duct-flow.png"), &results).unwrap();
    assert_png(&dir.join("duct-flow.png"));
    println!(
        "tolerance {:e} per step, threads {}",
        opts.tolerance, opts.threads
    );
    println!("{}", format_table(&results));
    for r in &results {
        println!(
            "{} k={}: centre speed {:.5e}, transient left ≈ {:.1e}, converged {}",
            r.case.label(),
            r.case.refinement,
            r.centre_speed,
            r.transient_estimate,
            r.converged
        );
    }
    println!("whole report: {total:.1} s wall time");
    assert!(results.iter().all(|r| r.converged));
    assert!(find(&results, 1, CollisionModel::Bgk).l2_error < 0.01);
}
