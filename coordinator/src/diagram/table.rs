//! The runs of a diagram as text: `diagram.csv` (one row per run, for spreadsheets and pandas)
//! and the table and fits `clogsim diagram` prints.

use std::fmt::Write as _;

use super::point::{RunPoint, RunState};
use super::scaling::Series;

/// File name of the CSV table.
pub const CSV_NAME: &str = "diagram.csv";

/// The CSV header: the knobs, then the outcome (time in time steps).
pub const CSV_HEADER: &str = "scene,width_ratio,capillary_number,shear_modulus,seed,friction,\
repulsion_strength,body_force,capsules,state,clog_state,decided_step,t_evac,escaped,last_step,results";

/// A CSV field: quoted (with inner quotes doubled) when it holds a comma, a quote or a newline.
fn field(text: &str) -> String {
    if text.contains([',', '"', '\n']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_owned()
    }
}

/// An optional number: empty when absent.
fn optional(v: Option<f64>) -> String {
    v.map_or_else(String::new, |v| format!("{v}"))
}

/// `diagram.csv` of `runs`: [`CSV_HEADER`], then one row per run in input order.
pub fn csv(runs: &[RunPoint]) -> String {
    let mut out = String::from(CSV_HEADER);
    out.push('\n');
    for r in runs {
        let row = [
            field(&r.name),
            format!("{}", r.width_ratio),
            format!("{}", r.capillary_number),
            format!("{}", r.shear_modulus),
            r.seed.map_or_else(String::new, |s| s.to_string()),
            format!("{}", r.friction),
            format!("{}", r.repulsion),
            format!("{}", r.body_force),
            r.capsules.to_string(),
            r.state.name().to_owned(),
            field(&r.state_label),
            optional(r.decided_step),
            optional(r.t_evac),
            r.escaped.to_string(),
            r.last_step.to_string(),
            field(&r.path.display().to_string()),
        ];
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}

/// The table of runs and the fits, as `clogsim diagram` prints them.
pub fn summary(runs: &[RunPoint], series: &[&Series]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<44} {:>5} {:>7} {:>5} {:>4} {:>6} {:<12} {:>9} {:>10} {:>11}",
        "scene", "D/d", "Ca", "seed", "μ", "ε̄", "state", "N", "T_evac", "last step"
    );
    for r in runs {
        let seed = r.seed.map_or_else(|| "—".to_owned(), |s| s.to_string());
        let t_evac = r
            .t_evac
            .map_or_else(|| "—".to_owned(), |t| format!("{t:.0}"));
        // An undecided run by what it is doing: running, interrupted, failed, …
        let state = match r.state {
            RunState::Undecided => r.state_label.as_str(),
            decided => decided.name(),
        };
        let _ = writeln!(
            out,
            "{:<44} {:>5} {:>7} {:>5} {:>4} {:>6.0e} {:<12} {:>9} {:>10} {:>11}",
            r.name,
            r.width_ratio,
            r.capillary_number,
            seed,
            r.friction,
            r.repulsion,
            state,
            format!("{}/{}", r.escaped, r.capsules),
            t_evac,
            r.last_step
        );
    }
    for s in series {
        let values: Vec<String> = s.points.iter().map(|p| format!("{}", p.0)).collect();
        let paper = s.knob.law(s.knob.paper_exponent());
        match (s.exponent(), &s.fit) {
            (Some(e), Some(fit)) => {
                let r2 = fit.r_squared.map_or_else(
                    || "two values: exact".to_owned(),
                    |r| format!("r² = {r:.3}"),
                );
                let _ = writeln!(
                    out,
                    "fit at {}: {} over {} runs at {} ({r2}); paper: {paper}",
                    s.fixed,
                    s.knob.law(e),
                    fit.points,
                    values.join(", ")
                );
            }
            _ => {
                let _ = writeln!(
                    out,
                    "no fit at {}: evacuated only at {} (needs two values); paper: {paper}",
                    s.fixed,
                    values.join(", ")
                );
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::{CSV_HEADER, csv, field};
    use crate::diagram::point::{RunPoint, RunState};

    #[test]
    fn csv_rows_match_the_header_and_quote_what_needs_it() {
        assert_eq!(field("plain"), "plain");
        assert_eq!(field("a,b"), "\"a,b\"");
        assert_eq!(field("say \"x\""), "\"say \"\"x\"\"\"");
        let run = RunPoint {
            path: "/runs/a,b/results.h5".into(),
            name: "paper-d3.25-ca0.1-seed1".into(),
            width_ratio: 3.25,
            capillary_number: 0.1,
            shear_modulus: 2.22e-3,
            seed: Some(1),
            friction: 0.0,
            repulsion: 1e-4,
            body_force: 2.22e-6,
            capsules: 38,
            radius: 4.0,
            state: RunState::Evacuated,
            state_label: "evacuated".into(),
            decided_step: Some(998000.0),
            t_evac: Some(998000.0),
            escaped: 38,
            last_step: 998000,
            escapees: Vec::new(),
        };
        let text = csv(&[run]);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], CSV_HEADER);
        assert_eq!(
            lines[1],
            "paper-d3.25-ca0.1-seed1,3.25,0.1,0.00222,1,0,0.0001,0.00000222,38,evacuated,\
             evacuated,998000,998000,38,998000,\"/runs/a,b/results.h5\""
        );
        assert_eq!(
            CSV_HEADER.split(',').count(),
            lines[1]
                .replace("\"/runs/a,b/results.h5\"", "x")
                .split(',')
                .count()
        );
    }
}
