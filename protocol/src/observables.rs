//! Live observables of a running simulation, published by the coordinator on
//! `clogsim/<run>/observables` for any tool that wants to watch (docs/PROTOCOL.md,
//! "Observables"): the run's progress, the escapee count N(t), the clog state, the health
//! figures, and a table of per-capsule numbers.
//!
//! The service keeps the latest sample for late joiners (history 1) and never waits for a
//! subscriber: a slow or stuck observer loses samples, the simulation does not slow down.
//! Payload: `[f64]` of `initial_capsules × columns` values, row k = capsule k (original index),
//! columns as [`CapsuleColumn`]; a capsule no longer present has NaN in its row.

use iceoryx2::prelude::ZeroCopySend;

use crate::messages::{Header, MessageKind};

/// Length of the NUL-padded scene name in [`ObservablesHeader::scene`].
pub const SCENE_NAME_LEN: usize = 64;

/// Phase of the run.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunPhase {
    /// Participants starting, no step done yet.
    Starting = 1,
    /// Stepping.
    Running = 2,
    /// Ended normally (step limit, steady state, or decided).
    Finished = 3,
    /// Stopped by Ctrl-C / SIGTERM with a checkpoint: `clogsim resume` continues it.
    Interrupted = 4,
    /// Ended by an error (the results file says which).
    Failed = 5,
}

impl RunPhase {
    /// The phase of code `v`, if it is one.
    pub fn from_u32(v: u32) -> Option<RunPhase> {
        Some(match v {
            1 => RunPhase::Starting,
            2 => RunPhase::Running,
            3 => RunPhase::Finished,
            4 => RunPhase::Interrupted,
            5 => RunPhase::Failed,
            _ => return None,
        })
    }

    /// Lower-case name (`starting`, `running`, `finished`, `interrupted`, `failed`).
    pub fn name(self) -> &'static str {
        match self {
            RunPhase::Starting => "starting",
            RunPhase::Running => "running",
            RunPhase::Finished => "finished",
            RunPhase::Interrupted => "interrupted",
            RunPhase::Failed => "failed",
        }
    }
}

/// The clog decision (docs/CLOGGING.md).
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClogCode {
    /// A scene without capsules: nothing to decide.
    None = 0,
    /// Not decided yet.
    Undecided = 1,
    /// Every capsule escaped.
    Evacuated = 2,
    /// A blockage outlasted the window.
    Clogged = 3,
}

impl ClogCode {
    /// The code of `v`, if it is one.
    pub fn from_u32(v: u32) -> Option<ClogCode> {
        Some(match v {
            0 => ClogCode::None,
            1 => ClogCode::Undecided,
            2 => ClogCode::Evacuated,
            3 => ClogCode::Clogged,
            _ => return None,
        })
    }

    /// Lower-case name (`none`, `undecided`, `evacuated`, `clogged`).
    pub fn name(self) -> &'static str {
        match self {
            ClogCode::None => "none",
            ClogCode::Undecided => "undecided",
            ClogCode::Evacuated => "evacuated",
            ClogCode::Clogged => "clogged",
        }
    }
}

/// The columns of one capsule's row in the observables payload (lattice units).
#[repr(usize)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CapsuleColumn {
    /// Centroid x of the enclosed volume (Δx).
    CentroidX = 0,
    /// Centroid y (Δx).
    CentroidY = 1,
    /// Centroid z, along the flow (Δx).
    CentroidZ = 2,
    /// Mean node velocity x (Δx/Δt).
    VelocityX = 3,
    /// Mean node velocity y (Δx/Δt).
    VelocityY = 4,
    /// Mean node velocity z (Δx/Δt).
    VelocityZ = 5,
    /// Taylor deformation D = (L − B)/(L + B) in the y–z plane.
    TaylorDeformation = 6,
    /// Inclination θ of the in-plane major axis against z (radians).
    Inclination = 7,
    /// Largest semi-axis of the equivalent ellipsoid (Δx).
    SemiAxisA = 8,
    /// Middle semi-axis (Δx).
    SemiAxisB = 9,
    /// Smallest semi-axis (Δx).
    SemiAxisC = 10,
    /// (V − V₀)/V₀, signed.
    VolumeDrift = 11,
}

/// Values per capsule row.
pub const CAPSULE_COLUMNS: usize = 12;

/// User header of an observables sample. Layout (offsets in bytes): header @0 (32 B, kind 11,
/// `step` = the step described), time f64 @32, total_steps u64 @40, pid u32 @48, phase u32 @52,
/// clog u32 @56, blocked u32 @60, initial_capsules u32 @64, present u32 @68, escapees u32 @72,
/// columns u32 @76, flow_rate f64 @80, flow_throughs f64 @88, since_progress f64 @96,
/// max_volume_drift f64 @104, min_gap f64 @112, mass f64 @120, max_speed f64 @128,
/// steps_per_second f64 @136, wall_seconds f64 @144, scene [u8; 64] @152; 216 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("clogsim::ObservablesHeader")]
pub struct ObservablesHeader {
    /// Header, kind [`MessageKind::Observables`].
    pub header: Header,
    /// t: lattice time of `step` (Δt).
    pub time: f64,
    /// The run's step limit.
    pub total_steps: u64,
    /// Process id of the coordinator (`clogsim`).
    pub pid: u32,
    /// [`RunPhase`] code.
    pub phase: u32,
    /// [`ClogCode`] code.
    pub clog: u32,
    /// 1 while a blockage is under way (no progress for ≥ `run.clog.blockage` t_c), else 0.
    pub blocked: u32,
    /// N₀: capsules at the start (= rows of the payload).
    pub initial_capsules: u32,
    /// Capsules still simulated.
    pub present: u32,
    /// N(t): capsules whose centroid passed the constriction exit.
    pub escapees: u32,
    /// Values per row (= [`CAPSULE_COLUMNS`]).
    pub columns: u32,
    /// Q: flow rate, Σu_z / L (Δx³/Δt).
    pub flow_rate: f64,
    /// τ: flow-through times of the opening so far, ∫Q dt / V_c (NaN without a constriction).
    pub flow_throughs: f64,
    /// Flow-through times since the last progress (escapee or capsule advance).
    pub since_progress: f64,
    /// Largest |V − V₀|/V₀ of any capsule since the last sample.
    pub max_volume_drift: f64,
    /// Smallest capsule–capsule or capsule–wall gap within the repulsion range since the last
    /// sample (Δx; +∞ if none).
    pub min_gap: f64,
    /// Σρ over the fluid nodes.
    pub mass: f64,
    /// max |u| over the fluid nodes (Δx/Δt).
    pub max_speed: f64,
    /// Steps per second of wall time over the last interval.
    pub steps_per_second: f64,
    /// Wall time of the run so far (s, including earlier pieces of a resumed run).
    pub wall_seconds: f64,
    /// Scene name, UTF-8, NUL-padded.
    pub scene: [u8; SCENE_NAME_LEN],
}

impl Default for ObservablesHeader {
    fn default() -> Self {
        ObservablesHeader {
            header: Header::default(),
            time: 0.0,
            total_steps: 0,
            pid: 0,
            phase: RunPhase::Starting as u32,
            clog: ClogCode::None as u32,
            blocked: 0,
            initial_capsules: 0,
            present: 0,
            escapees: 0,
            columns: CAPSULE_COLUMNS as u32,
            flow_rate: f64::NAN,
            flow_throughs: f64::NAN,
            since_progress: f64::NAN,
            max_volume_drift: f64::NAN,
            min_gap: f64::INFINITY,
            mass: f64::NAN,
            max_speed: f64::NAN,
            steps_per_second: f64::NAN,
            wall_seconds: 0.0,
            scene: [0; SCENE_NAME_LEN],
        }
    }
}

impl ObservablesHeader {
    /// An empty header of run `run_id` for scene `scene`, published by process `pid`.
    pub fn new(run_id: u64, scene: &str, pid: u32, total_steps: u64) -> ObservablesHeader {
        let mut name = [0u8; SCENE_NAME_LEN];
        let mut end = scene.len().min(SCENE_NAME_LEN);
        while !scene.is_char_boundary(end) {
            end -= 1;
        }
        name[..end].copy_from_slice(&scene.as_bytes()[..end]);
        ObservablesHeader {
            header: Header::new(MessageKind::Observables, run_id, 0),
            total_steps,
            pid,
            scene: name,
            ..ObservablesHeader::default()
        }
    }

    /// The scene name.
    pub fn scene_name(&self) -> String {
        crate::messages::decode_message(&self.scene)
    }

    /// The phase, if the code is known.
    pub fn run_phase(&self) -> Option<RunPhase> {
        RunPhase::from_u32(self.phase)
    }

    /// The clog decision, if the code is known.
    pub fn clog_code(&self) -> Option<ClogCode> {
        ClogCode::from_u32(self.clog)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    #[test]
    fn layout_is_what_the_protocol_document_says() {
        assert_eq!(offset_of!(ObservablesHeader, time), 32);
        assert_eq!(offset_of!(ObservablesHeader, total_steps), 40);
        assert_eq!(offset_of!(ObservablesHeader, pid), 48);
        assert_eq!(offset_of!(ObservablesHeader, phase), 52);
        assert_eq!(offset_of!(ObservablesHeader, clog), 56);
        assert_eq!(offset_of!(ObservablesHeader, blocked), 60);
        assert_eq!(offset_of!(ObservablesHeader, initial_capsules), 64);
        assert_eq!(offset_of!(ObservablesHeader, present), 68);
        assert_eq!(offset_of!(ObservablesHeader, escapees), 72);
        assert_eq!(offset_of!(ObservablesHeader, columns), 76);
        assert_eq!(offset_of!(ObservablesHeader, flow_rate), 80);
        assert_eq!(offset_of!(ObservablesHeader, flow_throughs), 88);
        assert_eq!(offset_of!(ObservablesHeader, since_progress), 96);
        assert_eq!(offset_of!(ObservablesHeader, max_volume_drift), 104);
        assert_eq!(offset_of!(ObservablesHeader, min_gap), 112);
        assert_eq!(offset_of!(ObservablesHeader, mass), 120);
        assert_eq!(offset_of!(ObservablesHeader, max_speed), 128);
        assert_eq!(offset_of!(ObservablesHeader, steps_per_second), 136);
        assert_eq!(offset_of!(ObservablesHeader, wall_seconds), 144);
        assert_eq!(offset_of!(ObservablesHeader, scene), 152);
        assert_eq!(size_of::<ObservablesHeader>(), 216);
        assert_eq!(CapsuleColumn::VolumeDrift as usize + 1, CAPSULE_COLUMNS);
    }

    #[test]
    fn codes_round_trip_and_the_scene_name_is_cut_at_a_character() {
        for p in [
            RunPhase::Starting,
            RunPhase::Running,
            RunPhase::Finished,
            RunPhase::Interrupted,
            RunPhase::Failed,
        ] {
            assert_eq!(RunPhase::from_u32(p as u32), Some(p));
        }
        assert_eq!(RunPhase::from_u32(9), None);
        for c in [
            ClogCode::None,
            ClogCode::Undecided,
            ClogCode::Evacuated,
            ClogCode::Clogged,
        ] {
            assert_eq!(ClogCode::from_u32(c as u32), Some(c));
        }
        let long = "é".repeat(40); // 80 bytes: cut to 64 = 32 whole characters
        let h = ObservablesHeader::new(7, &long, 1, 10);
        assert_eq!(h.scene_name(), "é".repeat(32));
        assert_eq!(h.header.kind, MessageKind::Observables as u32);
    }
}
