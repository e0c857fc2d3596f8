//! Checkpoints of the fluid: a run stopped after step n and resumed from its checkpoint is bit
//! for bit the run that never stopped (populations and moments compared as f64 bit patterns),
//! and a checkpoint is refused with a clear message by a solver of another lattice or scene,
//! and when the file is damaged.

use std::path::Path;
use std::time::Instant;

use fluid_proc::checkpoint::{restore_fluid, save_fluid};
use fluid_proc::d3q19::{Q, W};
use fluid_proc::force_field::ForceField;
use fluid_proc::{FluidSolver, Lattice, Relaxation};
use protocol::checkpoint::{Checkpoint, CheckpointError, scene_hash};

/// A directory of its own under the system's temporary directory, removed on drop (fluid-proc
/// has no `tempfile` dev-dependency).
struct TempDir(std::path::PathBuf);

impl TempDir {
    fn new() -> TempDir {
        use std::sync::atomic::{AtomicU32, Ordering};
        static SERIAL: AtomicU32 = AtomicU32::new(0);
        let p = std::env::temp_dir().join(format!(
            "clogsim-checkpoint-test-{}-{}",
            std::process::id(),
            SERIAL.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&p).unwrap();
        TempDir(p)
    }

    fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

const SCENE: &str = "[geometry]\n# the test channel of tests/checkpoint.rs\n";
const RUN: u64 = 0x5eed_0000_0001;

/// 9 × 7 × 12 nodes, x walls at rest, y walls moving obliquely, periodic z, a solid block with
/// an opening in x at z ∈ [5, 8).
fn channel() -> Lattice {
    let (nx, ny, nz) = (9, 7, 12);
    let mut l = Lattice::open_box(nx, ny, nz, [false, false, true]).with_moving_walls(
        [0.01, 0.0, -0.02],
        [-0.015, 0.0, 0.03],
        1.0,
    );
    for z in 5..8 {
        for y in 0..ny {
            for x in (0..3).chain(6..nx) {
                let i = l.index(x, y, z);
                l.solid[i] = true;
            }
        }
    }
    l
}

/// A fresh solver on `lattice` with a body force and a perturbed initial state.
fn solver(lattice: Lattice, relax: Relaxation, threads: usize) -> FluidSolver {
    let mut s =
        FluidSolver::new(lattice.clone(), relax, [2e-5, -1e-5, 3e-4], 1.0, threads).unwrap();
    let stride = s.stride();
    let mut f = s.populations();
    for (node, solid) in lattice.solid.iter().enumerate() {
        if !solid {
            for i in 0..Q {
                let a = ((node * 7 + i * 3) as f64 * 0.61).sin();
                f[i * stride + node] = W[i] * (1.0 + 0.01 * a);
            }
        }
    }
    s.set_populations(&f);
    s
}

/// The force field of step k: a smooth pattern that changes every step (like spread membrane
/// forces).
fn field(lattice: &Lattice, k: u64) -> ForceField {
    let mut f = ForceField::zeros(lattice.len());
    for node in 0..lattice.len() {
        let p = node as f64 * 0.13 + k as f64 * 0.7;
        f.fx[node] = 1e-4 * p.sin();
        f.fy[node] = -5e-5 * (1.3 * p).cos();
        f.fz[node] = 2e-4 * (0.4 * p).sin();
    }
    f
}

/// Step k of the test schedule: mostly with a force field, every fourth step a plain step
/// without stored moments, every ninth a batch step that stores them.
fn step(s: &mut FluidSolver, k: u64) {
    match k % 9 {
        8 => s.advance_by(1),
        _ if k % 4 == 3 => s.advance(false),
        _ => {
            let f = field(s.lattice(), k);
            s.advance_with_field(&f);
        }
    }
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// The complete observable state: populations and moments as bit patterns, the counters.
fn state(s: &FluidSolver) -> (Vec<u64>, [Vec<u64>; 4], u64, u64) {
    let m = s.moments();
    (
        bits(&s.populations()),
        [bits(&m.rho), bits(&m.ux), bits(&m.uy), bits(&m.uz)],
        s.step(),
        m.step,
    )
}

/// 2n steps in one go equal n steps, a checkpoint, a fresh solver (other thread count), the
/// restore and n more steps — for BGK and TRT, and for a stop right after a step that did not
/// store the moments (n = 23: step 22 is a plain step) as well as after one that did (n = 20).
#[test]
fn resumed_run_is_bit_identical() {
    let dir = TempDir::new();
    let hash = scene_hash(SCENE);
    for relax in [Relaxation::bgk(0.8), Relaxation::trt(1.1, 3.0 / 16.0)] {
        for n in [20u64, 23] {
            let mut a = solver(channel(), relax, 2);
            let mut at_n = None;
            for k in 0..2 * n {
                step(&mut a, k);
                if k + 1 == n {
                    at_n = Some(state(&a));
                }
            }
            assert!(a.status().unwrap().max_speed > 1e-4, "the flow must move");

            let mut b = solver(channel(), relax, 2);
            for k in 0..n {
                step(&mut b, k);
            }
            let path = dir.path().join(format!("fluid-{n}.ckpt"));
            save_fluid(&b, RUN, hash, &path).unwrap();
            drop(b);
            let mut c = solver(channel(), relax, 1);
            c.advance_by(3); // whatever a fresh solver did before is overwritten
            assert_eq!(
                restore_fluid(&mut c, &path, Some(RUN), None, hash).unwrap(),
                (n, path.clone())
            );
            assert!(
                state(&c) == at_n.clone().unwrap(),
                "{relax:?}, n = {n}: restored state"
            );
            assert_eq!(c.status().unwrap(), {
                let mut r = solver(channel(), relax, 1);
                restore_fluid(&mut r, &path, None, None, hash).unwrap();
                r.status().unwrap()
            });
            for k in n..2 * n {
                step(&mut c, k);
            }
            let (sa, sc) = (state(&a), state(&c));
            assert!(sa.0 == sc.0, "{relax:?}, n = {n}: populations differ");
            assert!(sa.1 == sc.1, "{relax:?}, n = {n}: moments differ");
            assert_eq!((sa.2, sa.3), (sc.2, sc.3), "{relax:?}, n = {n}: counters");
        }
    }
}

/// Saves a checkpoint of the test channel after 10 steps; returns the solver.
fn saved(path: &Path) -> FluidSolver {
    let mut s = solver(channel(), Relaxation::bgk(0.8), 1);
    for k in 0..10 {
        step(&mut s, k);
    }
    save_fluid(&s, RUN, scene_hash(SCENE), path).unwrap();
    s
}

/// Restores into a fresh channel solver and checks that a failed restore left it untouched.
fn restore_fails(lattice: Lattice, path: &Path, run: Option<u64>, hash: u64) -> CheckpointError {
    let mut s = solver(lattice, Relaxation::bgk(0.8), 1);
    let before = state(&s);
    let e = restore_fluid(&mut s, path, run, None, hash).unwrap_err();
    assert!(
        state(&s) == before,
        "a failed restore changed the solver: {e}"
    );
    e
}

#[test]
fn other_lattices_scenes_and_runs_are_refused() {
    let dir = TempDir::new();
    let path = dir.path().join("fluid.ckpt");
    saved(&path);
    let hash = scene_hash(SCENE);
    let name = path.display().to_string();

    let e = restore_fails(
        channel(),
        &path,
        None,
        scene_hash("[geometry]\nlength = 13\n"),
    );
    assert!(matches!(e, CheckpointError::SceneMismatch { .. }), "{e}");
    let msg = e.to_string();
    assert!(
        msg.contains(&name) && msg.contains("written for another scene"),
        "{msg}"
    );

    let e = restore_fails(channel(), &path, Some(RUN + 1), hash);
    assert!(matches!(e, CheckpointError::RunId { .. }), "{e}");

    let other = Lattice::open_box(9, 7, 13, [false, false, true]);
    let e = restore_fails(other, &path, None, hash);
    let msg = e.to_string();
    assert!(
        msg.contains("the checkpoint's lattice is 9×7×12 nodes (x×y×z), this solver's 9×7×13"),
        "{msg}"
    );
    assert!(
        msg.starts_with(&format!("checkpoint {name}: cannot restore")),
        "{msg}"
    );

    let mut periodic = channel();
    periodic.periodic = [true, false, true];
    let e = restore_fails(periodic, &path, None, hash);
    assert!(
        e.to_string()
            .contains("periodic along [z], this solver's along [x, z]"),
        "{e}"
    );

    let mut wider_opening = channel();
    for y in 0..7 {
        for z in 5..8 {
            let i = wider_opening.index(6, y, z);
            wider_opening.solid[i] = false;
        }
    }
    let e = restore_fails(wider_opening, &path, None, hash);
    assert!(e.to_string().contains("other solid nodes"), "{e}");

    let mut still = channel();
    still.moving_walls = None;
    let e = restore_fails(still, &path, None, hash);
    assert!(e.to_string().contains("this solver walls at rest"), "{e}");

    // A membrane checkpoint is not a fluid checkpoint.
    let membrane = dir.path().join("membrane.ckpt");
    protocol::checkpoint::CheckpointWriter::new("membrane", RUN, 10, hash)
        .write_atomically(&membrane)
        .unwrap();
    let e = restore_fails(channel(), &membrane, None, hash);
    assert!(matches!(e, CheckpointError::WrongRole { .. }), "{e}");
}

#[test]
fn a_restore_of_an_earlier_step_takes_the_previous_file_and_says_so() {
    let dir = TempDir::new();
    let path = dir.path().join("fluid.ckpt");
    let mut s = saved(&path); // step 10
    for k in 10..15 {
        step(&mut s, k);
    }
    let hash = scene_hash(SCENE);
    save_fluid(&s, RUN, hash, &path).unwrap(); // step 15; step 10 moves aside
    let previous = protocol::checkpoint::previous_path(&path);
    let mut r = solver(channel(), Relaxation::bgk(0.8), 1);
    assert_eq!(
        restore_fluid(&mut r, &path, Some(RUN), Some(10), hash).unwrap(),
        (10, previous)
    );
    assert_eq!(
        restore_fluid(&mut r, &path, Some(RUN), Some(15), hash).unwrap(),
        (15, path.clone())
    );
    assert!(bits(&r.populations()) == bits(&s.populations()));
    let mut q = solver(channel(), Relaxation::bgk(0.8), 1);
    let e = restore_fluid(&mut q, &path, Some(RUN), Some(12), hash).unwrap_err();
    assert!(
        matches!(e, CheckpointError::NoCheckpointOfStep { step: 12, .. }),
        "{e}"
    );
}

#[test]
fn damaged_files_are_refused() {
    let dir = TempDir::new();
    let path = dir.path().join("fluid.ckpt");
    saved(&path);
    let good = std::fs::read(&path).unwrap();
    let hash = scene_hash(SCENE);

    // One flipped bit in the middle of the populations.
    let mut bad = good.clone();
    bad[good.len() / 2] ^= 0x04;
    std::fs::write(&path, &bad).unwrap();
    let e = restore_fails(channel(), &path, None, hash);
    assert!(matches!(e, CheckpointError::Checksum { .. }), "{e}");
    assert!(e.to_string().contains("the file is corrupted"), "{e}");

    // Cut off, as by a crash of a writer that did not write atomically.
    std::fs::write(&path, &good[..good.len() - 1000]).unwrap();
    let e = restore_fails(channel(), &path, None, hash);
    assert!(matches!(e, CheckpointError::Truncated { .. }), "{e}");

    // Missing file.
    let e = restore_fails(channel(), &dir.path().join("none.ckpt"), None, hash);
    assert!(e.to_string().contains("none.ckpt: cannot open it"), "{e}");

    // The good file still restores.
    std::fs::write(&path, &good).unwrap();
    let mut s = solver(channel(), Relaxation::bgk(0.8), 1);
    assert_eq!(
        restore_fluid(&mut s, &path, Some(RUN), None, hash).unwrap(),
        (10, path.clone())
    );
}

/// Save and load time and file size of the paper channel (300 × 50 × 15, D = 10). Run with
/// `cargo test --release -p fluid-proc --test checkpoint -- --ignored --nocapture`.
#[test]
#[ignore = "timing of the paper channel; run in release with --ignored --nocapture"]
fn paper_channel_save_and_load_times() {
    let (w, h, l, d) = (50, 15, 300, 10);
    let mut lattice = Lattice::open_box(w, h, l, [false, false, true]);
    let left = (w - d) / 2;
    for z in 100..150 {
        for y in 0..h {
            for x in (0..left).chain(left + d..w) {
                let i = lattice.index(x, y, z);
                lattice.solid[i] = true;
            }
        }
    }
    let hash = scene_hash("paper channel");
    let mut s = FluidSolver::new(
        lattice.clone(),
        Relaxation::bgk(1.0),
        [0.0, 0.0, 2.22e-6],
        1.0,
        0,
    )
    .unwrap();
    s.advance_by(20);
    let dir = std::env::var_os("CHECKPOINT_BENCH_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(std::env::temp_dir);
    let path = dir.join(format!("clogsim-paper-{}.ckpt", std::process::id()));
    let mut fresh =
        FluidSolver::new(lattice, Relaxation::bgk(1.0), [0.0, 0.0, 2.22e-6], 1.0, 0).unwrap();
    let mut saves = Vec::new();
    let mut loads = Vec::new();
    let mut reads = Vec::new();
    let mut size = 0;
    for _ in 0..5 {
        let t = Instant::now();
        size = save_fluid(&s, RUN, hash, &path).unwrap();
        saves.push(t.elapsed().as_secs_f64());
        let t = Instant::now();
        let c = Checkpoint::read(&path).unwrap();
        reads.push(t.elapsed().as_secs_f64());
        drop(c);
        let t = Instant::now();
        restore_fluid(&mut fresh, &path, Some(RUN), None, hash).unwrap();
        loads.push(t.elapsed().as_secs_f64());
    }
    assert!(bits(&fresh.populations()) == bits(&s.populations()));
    // Where the time goes: the CRC-32 alone, over a buffer of the file's size.
    let buffer = vec![0x5au8; size as usize];
    let mut crcs = Vec::new();
    for _ in 0..5 {
        let t = Instant::now();
        let mut crc = protocol::checkpoint::Crc32::new();
        crc.update(&buffer);
        std::hint::black_box(crc.finish());
        crcs.push(t.elapsed().as_secs_f64());
    }
    std::fs::remove_file(&path).unwrap();
    let ms = |v: &[f64]| {
        let mut v: Vec<f64> = v.iter().map(|x| x * 1e3).collect();
        v.sort_by(f64::total_cmp);
        format!(
            "median {:.1} ms (min {:.1}, max {:.1})",
            v[v.len() / 2],
            v[0],
            v[v.len() - 1]
        )
    };
    println!(
        "paper channel 300x50x15: file {size} bytes ({:.1} MB) in {}",
        size as f64 / 1e6,
        dir.display()
    );
    println!("save (write + fsync + rename + dir fsync): {}", ms(&saves));
    println!("read + verify (Checkpoint::read):          {}", ms(&reads));
    println!("restore (read + verify + copy):            {}", ms(&loads));
    println!("CRC-32 of {size} bytes alone:            {}", ms(&crcs));
}
