use super::*;

#[test]
fn the_middle_half_flux_counts_from_the_quarter_to_the_three_quarter_escapee() {
    // 8 capsules escaping every 1000 steps from step 1000, the last one late at 20 000.
    let mut steps: Vec<Option<u64>> = (1..8).map(|k| Some(1000 * k)).collect();
    steps.push(Some(20_000));
    steps.swap(0, 5); // order of capsules does not matter
    let f = middle_half_flux(&steps, 8).expect("6 of 8 escaped");
    // k1 = 2 (step 2000), k2 = 6 (step 6000): 4 capsules in 4000 steps.
    assert_eq!((f.from_escapee, f.to_escapee), (2, 6));
    assert_eq!((f.from_step, f.to_step), (2000, 6000));
    assert!((f.capsules_per_1e5_steps - 100.0).abs() < 1e-12);
    assert_eq!(f.tail_steps, Some(14_000));
    // Not all out: no tail; too few out: nothing; 38 capsules: 10th to 29th.
    steps[7] = None;
    assert_eq!(middle_half_flux(&steps, 8).unwrap().tail_steps, None);
    assert_eq!(middle_half_flux(&steps[..5], 8), None);
    let many: Vec<Option<u64>> = (1..=38).map(|k| Some(100 * k)).collect();
    let f = middle_half_flux(&many, 38).unwrap();
    assert_eq!(
        (f.from_escapee, f.to_escapee, f.from_step, f.to_step),
        (10, 29, 1000, 2900)
    );
    assert_eq!(middle_half_flux(&many[..3], 3), None);
    // Both ends in one record: no rate.
    assert_eq!(middle_half_flux(&[Some(5); 8], 8), None);
}

/// A centroid at z (in front of the opening along x).
fn z(z: f64) -> Option<[f64; 3]> {
    Some([8.0, 5.0, z])
}

fn criterion() -> ClogCriterion {
    ClogCriterion {
        window: 3.0,
        blockage: 1.0,
        progress: 0.25,
        watch: ClogWatched::Entrance,
        clock: ClogClock::FreeFlow,
        entrance_depth: 1.5,
        stop_when_decided: true,
    }
}

/// [`watch`] on the flow clock.
fn flow_clock_watch(capsules: usize) -> ClogWatch {
    let mut c = criterion();
    c.clock = ClogClock::Flow;
    ClogWatch::new(150.0, 1000.0, 8.0, capsules, c)
}

/// Exit at z = 150, V_c = 1000, d = 8, so progress = 2 lattice units; Q = 12.5 per step →
/// one flow-through time every 80 steps (1/8 per 10 steps: exact in binary).
fn watch(capsules: usize) -> ClogWatch {
    ClogWatch::new(150.0, 1000.0, 8.0, capsules, criterion())
}

#[test]
fn capsules_passing_the_exit_or_removed_are_escapees_and_evacuation_is_decided() {
    let mut w = watch(3);
    w.observe(0, 12.5, &[z(100.0), z(120.0), z(140.0)]);
    let r = w.observe(50, 12.5, &[z(110.0), z(130.0), z(151.0)]);
    assert_eq!(r.escapees, 1);
    assert_eq!(w.escape_steps()[2], Some(50));
    assert_eq!(r.flow_throughs, 0.625);
    // Capsule 2 removed at the outlet (None) stays escaped once; capsule 1 passes.
    let r = w.observe(100, 12.5, &[z(120.0), z(150.0), None]);
    assert_eq!((r.escapees, r.present), (2, 2));
    assert_eq!(w.state(), ClogState::Undecided);
    let r = w.observe(150, 12.5, &[None, None, None]);
    assert_eq!(r.escapees, 3);
    assert_eq!(w.state(), ClogState::Evacuated);
    assert_eq!(w.evacuation_step(), Some(150));
    assert_eq!(w.decision().map(|d| d.step), Some(150));
}

#[test]
fn a_blockage_that_clears_is_transient_and_one_that_lasts_the_window_is_a_clog() {
    let mut w = watch(2);
    // Jiggling below the threshold (2 lattice units) is no progress.
    w.observe(0, 12.5, &[z(90.0), z(95.0)]);
    for k in 1..=15 {
        let wobble = if k % 2 == 0 { 0.5 } else { -0.5 };
        w.observe(k * 10, 12.5, &[z(90.0 + wobble), z(95.0 + 1.0 + wobble)]);
    }
    // 150 steps × Q 12.5 / V_c 1000 = 1.875 t_c without progress: a blockage, not a clog.
    assert_eq!(w.blockages().len(), 1);
    assert_eq!(w.blockages()[0].end_step, None);
    assert_eq!(w.state(), ClogState::Undecided);
    // Capsule 0 advances 2.5 > 2: the blockage ends, transient.
    w.observe(160, 12.5, &[z(92.5), z(96.0)]);
    let b = w.blockages()[0];
    assert_eq!((b.start_step, b.end_step), (0, Some(160)));
    assert_eq!(b.flow_throughs, 2.0);
    // Then nothing moves: 3 t_c = 240 steps later the run is clogged.
    let mut decided_at = None;
    for k in 17..=60 {
        w.observe(k * 10, 12.5, &[z(92.5), z(96.0)]);
        if decided_at.is_none() && w.state() == ClogState::Clogged {
            decided_at = Some(k * 10);
        }
    }
    assert_eq!(decided_at, Some(400));
    assert_eq!(w.blockages().len(), 2);
    assert_eq!(w.escapees(), 0);
    let d = w.decision().unwrap();
    assert_eq!(d.in_front, 2);
    assert!(d.reason.contains("plug the opening"), "{}", d.reason);
}

/// Each progress record names what reset the clock: the capsule that advanced most (with
/// its reference and new z, and its x against the opening), or the escapee, which wins over
/// an advance at the same record; other records name nothing.
#[test]
fn a_progress_record_names_the_capsule_that_reset_the_clock() {
    let mut w = watch(3);
    w.front = [4.0, 12.0, 80.0];
    let at = |x: f64, z: f64| Some([x, 5.0, z]);
    let first = w.observe(0, 12.5, &[at(8.0, 95.0), at(1.0, 90.0), at(8.0, 140.0)]);
    assert_eq!(first.progress, None);
    // Below the threshold (2) for all: nothing.
    let r = w.observe(10, 12.5, &[at(8.0, 96.0), at(1.0, 91.5), at(8.0, 141.0)]);
    assert_eq!(r.progress, None);
    // Capsule 1 (beside the opening) advances 3, capsule 0 only 2.5: capsule 1 is named.
    let r = w.observe(20, 12.5, &[at(8.0, 97.5), at(1.0, 93.0), at(8.0, 141.0)]);
    assert_eq!(
        r.progress,
        Some(ProgressBy::Advance {
            capsule: 1,
            from_z: 90.0,
            to_z: 93.0,
            x: 1.0
        })
    );
    let text = r.progress.unwrap().describe(w.opening_x());
    assert!(
        text.contains("capsule 1 advanced 3.00") && text.contains("3.00 beside"),
        "{text}"
    );
    // The references were reset at 20: capsule 0's 97.5 → 99 is 1.5, no progress; capsule 2
    // escapes while capsule 1 advances 4: the escape is named.
    let r = w.observe(30, 12.5, &[at(8.0, 99.0), at(1.0, 97.0), at(8.0, 151.0)]);
    assert_eq!(r.progress, Some(ProgressBy::Escape { capsule: 2 }));
    let r = w.observe(40, 12.5, &[at(8.0, 99.5), at(1.0, 97.0), None]);
    assert_eq!(r.progress, None);
}

#[test]
fn a_capsule_just_beside_the_opening_is_not_told_zero_beside() {
    let advance = |x: f64| ProgressBy::Advance {
        capsule: 4,
        from_z: 90.0,
        to_z: 92.5,
        x,
    };
    let opening = [20.5, 28.5];
    let text = advance(20.47).describe(opening);
    assert!(
        text.ends_with("0.03 beside the opening's edge x = 20.5"),
        "{text}"
    );
    let text = advance(28.51).describe(opening);
    assert!(
        text.ends_with("0.01 beside the opening's edge x = 28.5"),
        "{text}"
    );
    let text = advance(24.5).describe(opening);
    assert!(
        text.ends_with("at x = 24.50, in line with the opening"),
        "{text}"
    );
}

#[test]
fn capsules_stuck_beside_the_opening_are_told_apart_from_a_plug() {
    let mut w = watch(2);
    // Opening x ∈ [4, 12]; both capsules sit at x = 14 and 1 (the entrance corners).
    w.front = [4.0, 12.0, 80.0];
    for k in 0..=40u64 {
        w.observe(
            k * 10,
            12.5,
            &[Some([14.0, 5.0, 95.0]), Some([1.0, 5.0, 95.0])],
        );
    }
    let d = w.decision().expect("decided");
    assert_eq!((d.state, d.in_front), (ClogState::Clogged, 0));
    assert!(d.reason.contains("the opening is free"), "{}", d.reason);
}

#[test]
fn on_either_clock_a_slower_steady_flow_waits_longer_in_steps() {
    for make in [watch, flow_clock_watch] {
        let (mut fast, mut slow) = (make(1), make(1));
        let (mut t_fast, mut t_slow) = (None, None);
        for k in 0..=100u64 {
            fast.observe(k * 10, 12.5, &[z(100.0)]);
            slow.observe(k * 10, 6.25, &[z(100.0)]);
            if t_fast.is_none() && fast.state() == ClogState::Clogged {
                t_fast = Some(k * 10);
            }
            if t_slow.is_none() && slow.state() == ClogState::Clogged {
                t_slow = Some(k * 10);
            }
        }
        // Window 3 t_c: 240 steps at Q = 12.5, 480 at 6.25 (V_c = 1000).
        assert_eq!((t_fast, t_slow), (Some(240), Some(480)));
    }
}

/// Q = 12.5 for 100 steps, then falling linearly to 0 (a sealing plug) at step 300 and 0
/// after; one capsule sitting still in front of the opening.
fn sealing_plug(w: &mut ClogWatch) -> Vec<ClogRecord> {
    (0..=200u64)
        .map(|k| {
            let step = k * 10;
            let q = if step <= 100 {
                12.5
            } else {
                (12.5 * (300.0 - step as f64) / 200.0).max(0.0)
            };
            w.observe(step, q, &[z(100.0)])
        })
        .collect()
}

#[test]
fn the_free_flow_clock_times_a_sealing_plug_at_the_flow_of_the_free_opening() {
    let mut w = watch(1);
    let records = sealing_plug(&mut w);
    // τ = step · Q_free / V_c whatever Q does after its peak: 3 t_c at step 240.
    assert_eq!(w.peak_flow(), Some(12.5));
    assert_eq!(records[24].flow_throughs, 3.0);
    assert_eq!(records[200].flow_throughs, 25.0);
    let d = w.decision().expect("a sealed plug is decided");
    assert_eq!((d.state, d.step, d.in_front), (ClogState::Clogged, 240, 1));
    assert!(d.reason.contains("free-flow clock"), "{}", d.reason);
}

#[test]
fn the_flow_clock_slows_as_a_plug_seals_the_opening_and_stops_when_it_is_sealed() {
    let mut w = flow_clock_watch(1);
    let records = sealing_plug(&mut w);
    // ∫Q dt: 1250 to step 100, then the triangle 12.5·200/2 = 1250: 2.5 t_c in all, which
    // never reaches the window of 3 — the flow clock cannot decide a perfect seal.
    assert_eq!(records[10].flow_throughs, 1.25);
    assert!((records[30].flow_throughs - 2.5).abs() < 1e-12);
    assert_eq!(records[200].flow_throughs, records[30].flow_throughs);
    assert_eq!(w.state(), ClogState::Undecided);
    assert_eq!(w.blockages().len(), 1);
    // The peak is kept on either clock (for reports).
    assert_eq!(w.peak_flow(), Some(12.5));
}

#[test]
fn the_free_flow_clock_follows_a_flow_that_is_still_developing() {
    // Q = 0 at the record of step 0 (no flow computed yet), 6.25 at step 10, 12.5 from
    // step 20 on: the clock runs at the peak so far, so τ(20) is the trapezoid of the rising
    // flow, 0.125 t_c, and then grows by 1/8 per 10 steps — not stuck at a first Q of 0.
    let mut w = watch(1);
    let mut last = None;
    for k in 0..=40u64 {
        let q = (k as f64 * 6.25).min(12.5);
        let r = w.observe(k * 10, q, &[z(100.0)]);
        if k == 2 {
            assert_eq!(r.flow_throughs, 0.125);
        }
        last = Some(r);
    }
    // Window 3 t_c: 0.125 + 23/8 = 3 at step 20 + 230 = 250.
    assert_eq!(w.decision().map(|d| d.step), Some(250));
    assert_eq!(last.map(|r| r.flow_throughs), Some(4.875));
}

#[test]
fn steady_motion_upstream_is_progress() {
    let mut w = watch(1);
    for k in 0..=100u64 {
        // 2 lattice units (the threshold) per 200 steps = 2.5 t_c < window 3.
        w.observe(k * 10, 12.5, &[z(50.0 + k as f64 * 0.1)]);
    }
    assert_eq!(w.state(), ClogState::Undecided);
}

/// Two capsules pressed against the block face at z = 95 (the entrance zone of the paper's
/// channel starts at 100 − 1.5·8 = 88) and one still drifting far upstream, 2 lattice units
/// (the progress threshold) per 200 steps = 2.5 t_c.
fn settled_entrance_and_a_drifter(w: &mut ClogWatch, records: u64) -> Option<u64> {
    let mut decided_at = None;
    for k in 0..=records {
        let drifter = Some([25.0, 5.0, 20.0 + k as f64 * 0.1]);
        w.observe(k * 10, 12.5, &[z(95.0), Some([18.0, 5.0, 95.5]), drifter]);
        if decided_at.is_none() && w.state() == ClogState::Clogged {
            decided_at = Some(k * 10);
        }
    }
    decided_at
}

#[test]
fn a_capsule_drifting_far_upstream_does_not_hold_the_clock_of_a_settled_entrance() {
    let mut entrance = watch(3);
    entrance.entrance_z = Some(88.0);
    // Window 3 t_c = 240 steps after the first record.
    assert_eq!(
        settled_entrance_and_a_drifter(&mut entrance, 100),
        Some(240)
    );
    let reason = &entrance.decision().unwrap().reason;
    assert!(
        reason.contains("in front of the opening (z ≥ 88.0)"),
        "{reason}"
    );
    // Watching every capsule upstream, the drifter is progress every 200 steps.
    let mut upstream = ClogWatch::new(
        150.0,
        1000.0,
        8.0,
        3,
        ClogCriterion {
            watch: ClogWatched::Upstream,
            ..criterion()
        },
    );
    upstream.entrance_z = Some(88.0);
    assert_eq!(settled_entrance_and_a_drifter(&mut upstream, 100), None);
    assert!(upstream.since_progress() < 2.5 + 1e-12);
}

/// A plug in line with the opening (x range [20, 30]; watched in line: 16 < x < 34 with
/// r = 4) standing still at z = 95, and a capsule `beside` at x = `beside_x` on the block
/// face creeping 2 lattice units (the threshold) per 200 steps = 2.5 t_c; the plug leaves
/// the zone (to z = 80, upstream of it) from record `plug_leaves` on. Returns the step the
/// run is decided clogged at (window 3 t_c).
fn plug_and_compacting_pile(watch: ClogWatched, beside_x: f64, plug_leaves: u64) -> Option<u64> {
    let mut w = ClogWatch::new(
        150.0,
        1000.0,
        8.0,
        2,
        ClogCriterion {
            watch,
            ..criterion()
        },
    );
    w.front = [20.0, 30.0, 76.0];
    w.entrance_z = Some(88.0);
    let mut decided_at = None;
    for k in 0..=100u64 {
        let plug_z = if k < plug_leaves { 95.0 } else { 80.0 };
        let beside = Some([beside_x, 5.0, 89.0 + k as f64 * 0.1]);
        w.observe(k * 10, 12.5, &[Some([25.0, 5.0, plug_z]), beside]);
        if decided_at.is_none() && w.state() == ClogState::Clogged {
            decided_at = Some(k * 10);
            let reason = &w.decision().unwrap().reason;
            if watch == ClogWatched::Opening {
                assert!(
                    reason.contains("in line with it (z ≥ 88.0, 16.0 < x < 34.0)"),
                    "{reason}"
                );
            }
        }
    }
    decided_at
}

/// `watch = "opening"`: the creep of a pile on the block face beside the opening is not
/// progress while a capsule in line with the opening is in the zone; a capsule whose body
/// overlaps the opening across x is watched; with the opening's lane empty every capsule
/// upstream is watched again. `watch = "entrance"` counts the creep.
#[test]
fn the_opening_watch_ignores_a_pile_compacting_beside_the_opening() {
    use ClogWatched::{Entrance, Opening};
    // Beside it (x = 5, 11 from the opening's edge): opening decides at 3 t_c = 240 steps.
    assert_eq!(plug_and_compacting_pile(Opening, 5.0, u64::MAX), Some(240));
    assert_eq!(plug_and_compacting_pile(Entrance, 5.0, u64::MAX), None);
    // Its body overlaps the opening (x = 17 > 20 − 4): watched, its creep is progress.
    assert_eq!(plug_and_compacting_pile(Opening, 17.0, u64::MAX), None);
    // Just out of line (x = 15.9): not watched.
    assert_eq!(plug_and_compacting_pile(Opening, 15.9, u64::MAX), Some(240));
    // The plug leaves the zone at record 10 (progress: it moved, but backwards, so not an
    // advance); with nobody in line every capsule upstream is watched and the creep counts.
    assert_eq!(plug_and_compacting_pile(Opening, 5.0, 10), None);
}

#[test]
fn with_an_empty_entrance_every_capsule_upstream_is_watched() {
    let mut w = watch(1);
    w.entrance_z = Some(88.0);
    for k in 0..=100u64 {
        // Still on its way, far upstream: 2 lattice units per 2.5 t_c < window 3.
        w.observe(k * 10, 12.5, &[z(50.0 + k as f64 * 0.1)]);
    }
    assert_eq!(w.state(), ClogState::Undecided);
    // Each 2.5 t_c without progress is a blockage (≥ 1 t_c) that the next advance ends.
    let b = w.blockages();
    assert_eq!(b.len(), 5);
    assert!(b[..4].iter().all(|b| b.end_step.is_some()), "{b:?}");
}

#[test]
fn a_capsule_arriving_in_the_entrance_zone_is_progress() {
    let mut w = watch(2);
    w.entrance_z = Some(88.0);
    // One capsule at the face; the other approaches at 0.5 per record from z = 80: its
    // advance counts only once it is inside the zone, at z = 88 (8 units past its reference).
    let mut entered = None;
    for k in 0..=20u64 {
        let r = w.observe(k * 10, 12.5, &[z(95.0), z(80.0 + 0.5 * k as f64)]);
        if k > 0 && r.since_progress == 0.0 && entered.is_none() {
            entered = Some(k);
        }
    }
    assert_eq!(entered, Some(16));
}

#[test]
fn a_resumed_watch_keeps_its_progress_and_takes_the_criterion_of_the_scene() {
    let mut old = watch(2);
    old.front = [4.0, 12.0, 80.0];
    old.observe(0, 12.5, &[z(90.0), z(95.0)]);
    old.observe(100, 12.5, &[z(90.5), z(151.0)]);
    // A checkpoint written before `watch`, `entrance_depth` and `entrance_z` existed.
    let mut json = serde_json::to_value(&old).unwrap();
    let fields = json.as_object_mut().unwrap();
    fields.remove("entrance_z");
    let criterion = fields["criterion"].as_object_mut().unwrap();
    criterion.remove("watch");
    criterion.remove("entrance_depth");
    let saved: ClogWatch = serde_json::from_value(json).expect("an old checkpoint loads");
    assert_eq!(saved.entrance_z, None);
    assert_eq!(saved.criterion.watch, ClogWatched::Entrance);
    let mut fresh = watch(2);
    fresh.entrance_z = Some(88.0);
    fresh.criterion.window = 4.0;
    fresh.restore_progress(&saved);
    assert_eq!(
        (fresh.entrance_z, fresh.criterion.window),
        (Some(88.0), 4.0)
    );
    assert_eq!(fresh.escape_steps(), &[None, Some(100)]);
    assert_eq!(fresh.flow_throughs(), old.flow_throughs());
    assert_eq!(fresh.since_progress(), old.since_progress());
}

#[test]
fn a_run_resumed_from_a_checkpoint_before_the_clock_choice_keeps_the_flow_clock() {
    let mut old = flow_clock_watch(1);
    old.front = [4.0, 12.0, 80.0];
    old.observe(0, 12.5, &[z(100.0)]);
    old.observe(100, 6.25, &[z(100.0)]);
    // A checkpoint written before `clock` and `peak_flow` existed: it ran on the flow clock.
    let mut json = serde_json::to_value(&old).unwrap();
    let fields = json.as_object_mut().unwrap();
    fields.remove("clock");
    fields.remove("peak_flow");
    fields["criterion"].as_object_mut().unwrap().remove("clock");
    let saved: ClogWatch = serde_json::from_value(json).expect("an old checkpoint loads");
    assert_eq!(saved.clock(), ClogClock::Flow);
    // The scene (now free-flow by default) does not change the clock of the run …
    let mut fresh = watch(1);
    assert_eq!(fresh.restore_progress(&saved), Some(ClogClock::FreeFlow));
    assert_eq!(fresh.clock(), ClogClock::Flow);
    assert_eq!(fresh.criterion.clock, ClogClock::Flow);
    assert_eq!(fresh.peak_flow(), None);
    // … which goes on counting the flow that passes: 6.25·100/1000 more.
    let r = fresh.observe(200, 6.25, &[z(100.0)]);
    assert_eq!(r.flow_throughs, old.flow_throughs() + 0.625);
    // A checkpoint on the clock the scene asks for restores without a word.
    let mut same = watch(1);
    assert_eq!(same.restore_progress(&watch(1)), None);
    assert_eq!(same.clock(), ClogClock::FreeFlow);
}
