//! The coordinator's side of the membrane services and of the per-step node exchange: creates
//! them (the exchange itself runs between the participants, the coordinator only keeps its
//! services alive), takes the mesh topology and the capsule snapshots.

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use protocol::messages::{
    Command, MembraneStatus, MessageKind, NodeHeader, RosterHeader, TopologyHeader, Vec3,
    as_triples, valid_capsule_ids,
};
use protocol::services::{EVENT_MESSAGE, ExchangeServices, MembraneServices, Side};

use super::RunError;
use super::fluid_link::svc;
use super::status_port::StatusPort;

/// The coordinator's ports that drive the membrane participant.
pub struct MembranePorts<S: iceoryx2::service::Service> {
    /// Its status reports.
    pub status: StatusPort<S, MembraneStatus>,
    /// Its commands.
    pub command: Publisher<S, Command, ()>,
    /// Its wake-up.
    pub wake: iceoryx2::port::notifier::Notifier<S>,
}

/// The mesh of one capsule as the membrane participant announced it.
#[derive(Debug, Clone)]
pub struct Topology {
    /// Nodes of one capsule.
    pub nodes_per_capsule: usize,
    /// Capsules at the start.
    pub capsules: usize,
    /// Triangles (node indices within one capsule).
    pub triangles: Vec<[u32; 3]>,
    /// V₀ of one capsule.
    pub reference_volume: f64,
    /// A₀ of one capsule.
    pub reference_area: f64,
}

/// Coordinator-side ports of the membrane services.
pub struct MembraneLink<S: iceoryx2::service::Service> {
    run_id: u64,
    _services: MembraneServices<S>,
    _exchange: ExchangeServices<S>,
    capsules: Subscriber<S, [Vec3], NodeHeader>,
    topology: Subscriber<S, [u32], TopologyHeader>,
    roster: Subscriber<S, [u32], RosterHeader>,
}

/// The capsules present from step `step` on, by original index, in array order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Roster {
    /// First step at which it holds.
    pub step: u64,
    /// Original capsule indices (0 … N₀ − 1).
    pub ids: Vec<u32>,
}

impl<S: iceoryx2::service::Service> MembraneLink<S> {
    /// Creates the membrane and exchange services of run `run_id` (after the fluid services,
    /// which own the scene and the coordinator's wake-up).
    pub fn create(node: &Node<S>, run_id: u64) -> Result<(Self, MembranePorts<S>), RunError> {
        let services = MembraneServices::<S>::new(node, run_id, Side::Create)?;
        let exchange = ExchangeServices::<S>::new(node, run_id, Side::Create)?;
        let ports = MembranePorts {
            status: StatusPort::new(
                run_id,
                "membrane/status",
                services
                    .status
                    .subscriber_builder()
                    .create()
                    .map_err(svc("membrane/status", "create subscriber"))?,
            ),
            command: services
                .command
                .publisher_builder()
                .create()
                .map_err(svc("membrane/command", "create publisher"))?,
            wake: services
                .membrane_wake
                .notifier_builder()
                .default_event_id(EventId::new(EVENT_MESSAGE))
                .create()
                .map_err(svc("membrane/wake", "create notifier"))?,
        };
        let capsules = services
            .capsules
            .subscriber_builder()
            .create()
            .map_err(svc("membrane/capsules", "create subscriber"))?;
        let topology = services
            .topology
            .subscriber_builder()
            .create()
            .map_err(svc("membrane/topology", "create subscriber"))?;
        let roster = services
            .roster
            .subscriber_builder()
            .create()
            .map_err(svc("membrane/roster", "create subscriber"))?;
        Ok((
            MembraneLink {
                run_id,
                _services: services,
                _exchange: exchange,
                capsules,
                topology,
                roster,
            },
            ports,
        ))
    }

    /// The topology the membrane published before it said `ready`.
    pub fn take_topology(&mut self) -> Result<Topology, RunError> {
        let sample = self
            .topology
            .receive()
            .map_err(svc("membrane/topology", "receive"))?
            .ok_or_else(|| RunError::Missing {
                what: "the membrane's mesh topology (membrane/topology, sent before `ready`)"
                    .into(),
            })?;
        let h = *sample.user_header();
        h.header
            .check(MessageKind::Topology, self.run_id)
            .map_err(|source| RunError::Protocol {
                peer: "membrane".into(),
                source,
            })?;
        let p = sample.payload();
        let npc = h.nodes_per_capsule as usize;
        let valid = p.len() == 3 * h.triangles as usize
            && h.triangles > 0
            && p.iter().all(|&v| (v as usize) < npc)
            && h.reference_volume.is_finite()
            && h.reference_volume > 0.0
            && h.reference_area.is_finite()
            && h.reference_area > 0.0;
        if !valid {
            return Err(RunError::Missing {
                what: format!(
                    "a valid mesh topology: got {} indices for {} triangles of {npc} nodes, V₀ = {}, A₀ = {} (indices must be < nodes, V₀ and A₀ > 0)",
                    p.len(),
                    h.triangles,
                    h.reference_volume,
                    h.reference_area
                ),
            });
        }
        Ok(Topology {
            nodes_per_capsule: npc,
            capsules: h.capsules as usize,
            triangles: p.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
            reference_volume: h.reference_volume,
            reference_area: h.reference_area,
        })
    }

    /// The newest roster the membrane published, if one came since the last call; checked
    /// against the initial count N₀ (ids distinct, increasing and < N₀).
    pub fn take_roster(&mut self, initial: usize) -> Result<Option<Roster>, RunError> {
        let mut newest = None;
        while let Some(sample) = self
            .roster
            .receive()
            .map_err(svc("membrane/roster", "receive"))?
        {
            let h = *sample.user_header();
            h.header
                .check(MessageKind::Roster, self.run_id)
                .map_err(|source| RunError::Protocol {
                    peer: "membrane".into(),
                    source,
                })?;
            let ids = sample.payload();
            let valid = ids.len() == h.capsules as usize
                && h.initial_capsules as usize == initial
                && h.removed_total as usize + ids.len() == initial
                && valid_capsule_ids(ids, initial);
            if !valid {
                return Err(RunError::Missing {
                    what: format!(
                        "a valid capsule roster at step {}: got {} ids (header: {} present, {} initial, {} removed) for {initial} capsules; ids must be increasing and < {initial}",
                        h.header.step,
                        ids.len(),
                        h.capsules,
                        h.initial_capsules,
                        h.removed_total
                    ),
                });
            }
            newest = Some(Roster {
                step: h.header.step,
                ids: ids.to_vec(),
            });
        }
        Ok(newest)
    }

    /// Takes the capsule snapshot of `step` (sent before the status that announced it) and
    /// passes the positions and velocities to `consume`.
    pub fn take_capsules(
        &mut self,
        step: u64,
        capsules: usize,
        nodes_per_capsule: usize,
        consume: impl FnOnce(&[[f64; 3]], &[[f64; 3]]) -> Result<(), RunError>,
    ) -> Result<(), RunError> {
        let sample = self
            .capsules
            .receive()
            .map_err(svc("membrane/capsules", "receive"))?
            .ok_or_else(|| RunError::Missing {
                what: format!("capsule snapshot of step {step}"),
            })?;
        let h = *sample.user_header();
        h.check(
            MessageKind::CapsuleSnapshot,
            self.run_id,
            step,
            None,
            capsules as u32,
            nodes_per_capsule as u32,
            sample.payload().len(),
        )
        .map_err(|e| RunError::Missing {
            what: format!("a valid capsule snapshot of step {step}: {e}"),
        })?;
        let all = as_triples(sample.payload());
        let (x, u) = all.split_at(h.nodes as usize);
        consume(x, u)
    }
}
