//! What a run has spent so far, over all its segments (a resumed run starts from its
//! checkpoint's totals): the fluid's compute seconds, the split by component and wall seconds.

use std::time::Instant;

use protocol::messages::FluidStatus;

use super::TimeSplit;
use super::bookkeeping::Bookkeeping;
use super::capsule_recorder::CapsuleRecorder;

/// Running time totals of a run.
#[derive(Debug, Clone, Copy)]
pub(super) struct TimeSpent {
    /// Fluid compute seconds (stream–collide and IBM), all segments.
    pub compute_seconds: f64,
    /// The fluid's part of the split, all segments; the membrane's part is kept by the capsule
    /// recorder (see [`Self::split`]).
    fluid_split: TimeSplit,
    /// Wall seconds of the segments before this one.
    earlier_wall: f64,
    /// When this segment started.
    started: Instant,
}

impl TimeSpent {
    /// Totals at the start of a segment: zero, or those of the checkpoint it resumes.
    pub fn starting(resume: Option<&Bookkeeping>) -> TimeSpent {
        TimeSpent {
            compute_seconds: resume.map_or(0.0, |b| b.compute_seconds),
            fluid_split: resume.map_or_else(TimeSplit::default, |b| b.split),
            earlier_wall: resume.map_or(0.0, |b| b.wall_seconds),
            started: Instant::now(),
        }
    }

    /// Adds the seconds of one leg as the fluid reported them at its end.
    pub fn add_fluid_leg(&mut self, s: &FluidStatus) {
        self.compute_seconds += s.compute_seconds;
        self.fluid_split.lbm += s.compute_seconds - s.ibm_seconds;
        self.fluid_split.ibm += s.ibm_seconds;
        self.fluid_split.fluid_wait += s.wait_seconds;
    }

    /// Wall seconds of the run so far, all segments.
    pub fn wall_seconds(&self) -> f64 {
        self.earlier_wall + self.started.elapsed().as_secs_f64()
    }

    /// The split by component: the fluid's from the legs, the membrane's from the capsule
    /// recorder if the run has one (else as restored).
    pub fn split(&self, capsules: Option<&CapsuleRecorder>) -> TimeSplit {
        match capsules {
            Some(c) => TimeSplit {
                membrane: c.compute_seconds,
                membrane_wait: c.wait_seconds,
                ..self.fluid_split
            },
            None => self.fluid_split,
        }
    }
}
