//! Service names and the service set of a run, generic over the iceoryx2 service type
//! (`ipc::Service` between processes, `local::Service` inside one process).
//!
//! Every name starts with `clogsim/<run id as 16 hex digits>/`, so two runs on one machine never
//! meet. Every service carries the attribute `clogsim-protocol-version` = [`PROTOCOL_VERSION`];
//! a participant of another version is refused when it opens the service.

use std::fmt::Debug;

use iceoryx2::prelude::*;
use iceoryx2::service::attribute::{AttributeKey, AttributeValue};
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::messages::{
    Command, FieldHeader, FluidStatus, Header, MembraneStatus, NodeHeader, PROTOCOL_VERSION,
    RosterHeader, TopologyHeader, Vec3,
};
use crate::observables::ObservablesHeader;

/// Attribute key carrying the protocol version on every service.
pub const PROTOCOL_ATTRIBUTE: &str = "clogsim-protocol-version";

/// Attribute key of a run's `observables` service naming the clock of the clog criterion,
/// the unit of the header's `flow_throughs` (τ) and `since_progress`: `free-flow` (t_c at the
/// highest flow rate so far) or `flow` (t_c at each record's flow rate), docs/CLOGGING.md
/// "The clock". Only runs with a clog criterion (capsules and a constriction) carry it, and
/// observers must not require it (runs of clogsim before 2026-12-21 lack it).
pub const CLOG_CLOCK_ATTRIBUTE: &str = "clogsim-clog-clock";

/// Event id: "a message is waiting for you".
pub const EVENT_MESSAGE: usize = 1;

/// Errors creating or opening services and ports.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// An iceoryx2 call failed.
    #[error("iceoryx2 service `{service}`: {action} failed: {detail}")]
    Iceoryx {
        /// Service name.
        service: String,
        /// What was attempted.
        action: &'static str,
        /// iceoryx2's error.
        detail: String,
    },
}

impl ServiceError {
    /// iceoryx2's error `e` of `action` (create, send, receive, …) on the service `service`,
    /// its detail as iceoryx2 prints it (`{e:?}`). Built only once a call has failed, so the
    /// ports that run every time step allocate nothing on success.
    pub fn iceoryx(service: impl Into<String>, action: &'static str, e: impl Debug) -> Self {
        Self::failed(service, action, format!("{e:?}"))
    }

    /// The failure of `action` on the service `service`, described by `detail`.
    pub fn failed(service: impl Into<String>, action: &'static str, detail: String) -> Self {
        ServiceError::Iceoryx {
            service: service.into(),
            action,
            detail,
        }
    }
}

fn fail<'a>(service: &'a str, action: &'static str) -> impl Fn(String) -> ServiceError + 'a {
    move |detail| ServiceError::failed(service, action, detail)
}

/// Names of a run's services.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceNames {
    prefix: String,
}

impl ServiceNames {
    /// The names of run `run_id`.
    pub fn new(run_id: u64) -> ServiceNames {
        ServiceNames {
            prefix: format!("clogsim/{run_id:016x}"),
        }
    }
    /// `clogsim/<run>`: common prefix.
    pub fn prefix(&self) -> &str {
        &self.prefix
    }
    /// Scene text ([u8] with a [`Header`]; history 1 for late joiners).
    pub fn scene(&self) -> String {
        format!("{}/scene", self.prefix)
    }
    /// Commands to the fluid ([`Command`]).
    pub fn fluid_command(&self) -> String {
        format!("{}/fluid/command", self.prefix)
    }
    /// Status of the fluid ([`FluidStatus`]).
    pub fn fluid_status(&self) -> String {
        format!("{}/fluid/status", self.prefix)
    }
    /// Field snapshots of the fluid ([f64] with a [`FieldHeader`]).
    pub fn fluid_fields(&self) -> String {
        format!("{}/fluid/fields", self.prefix)
    }
    /// Event: wakes the fluid (a command or the scene is waiting).
    pub fn fluid_wake(&self) -> String {
        format!("{}/fluid/wake", self.prefix)
    }
    /// Event: wakes the coordinator (a status or a snapshot is waiting).
    pub fn coordinator_wake(&self) -> String {
        format!("{}/coordinator/wake", self.prefix)
    }
    /// Commands to the membrane ([`Command`]).
    pub fn membrane_command(&self) -> String {
        format!("{}/membrane/command", self.prefix)
    }
    /// Status of the membrane ([`MembraneStatus`]).
    pub fn membrane_status(&self) -> String {
        format!("{}/membrane/status", self.prefix)
    }
    /// Capsule snapshots ([`Vec3`] with a [`NodeHeader`]: positions, then velocities).
    pub fn membrane_capsules(&self) -> String {
        format!("{}/membrane/capsules", self.prefix)
    }
    /// Mesh topology (`[u32]` triangles with a [`TopologyHeader`]; history 1).
    pub fn membrane_topology(&self) -> String {
        format!("{}/membrane/topology", self.prefix)
    }
    /// Capsule roster (`[u32]` original capsule indices with a [`RosterHeader`]; history 1).
    pub fn membrane_roster(&self) -> String {
        format!("{}/membrane/roster", self.prefix)
    }
    /// Event: wakes the membrane (a command, the scene or fluid velocities are waiting).
    pub fn membrane_wake(&self) -> String {
        format!("{}/membrane/wake", self.prefix)
    }
    /// Node positions and forces of each step, membrane → fluid ([`Vec3`] with a [`NodeHeader`]).
    pub fn exchange_nodes(&self) -> String {
        format!("{}/exchange/nodes", self.prefix)
    }
    /// Fluid velocities at the nodes of each step, fluid → membrane ([`Vec3`] with a [`NodeHeader`]).
    pub fn exchange_velocities(&self) -> String {
        format!("{}/exchange/velocities", self.prefix)
    }
    /// Live observables, coordinator → any observer (`[f64]` with an
    /// [`ObservablesHeader`]; history 1; never blocks the publisher).
    pub fn observables(&self) -> String {
        format!("{}/observables", self.prefix)
    }
}

/// Publish-subscribe service of payload `P` and user header `H`.
pub type PubSub<S, P, H> = publish_subscribe::PortFactory<S, P, H>;

/// The services between the coordinator and the fluid participant.
pub struct FluidServices<S: iceoryx2::service::Service> {
    /// Scene text.
    pub scene: PubSub<S, [u8], Header>,
    /// Commands to the fluid.
    pub command: PubSub<S, Command, ()>,
    /// Fluid status.
    pub status: PubSub<S, FluidStatus, ()>,
    /// Field snapshots.
    pub fields: PubSub<S, [f64], FieldHeader>,
    /// Wakes the fluid.
    pub fluid_wake: event::PortFactory<S>,
    /// Wakes the coordinator.
    pub coordinator_wake: event::PortFactory<S>,
}

fn key() -> Result<AttributeKey, String> {
    AttributeKey::try_from(PROTOCOL_ATTRIBUTE).map_err(|e| format!("{e:?}"))
}
fn value() -> Result<AttributeValue, String> {
    AttributeValue::try_from(PROTOCOL_VERSION.to_string().as_str()).map_err(|e| format!("{e:?}"))
}
fn specifier() -> Result<AttributeSpecifier, String> {
    specifier_with(None)
}
/// The protocol version and, if given, one more attribute `(key, value)`.
fn specifier_with(extra: Option<(&str, &str)>) -> Result<AttributeSpecifier, String> {
    let spec = AttributeSpecifier::new()
        .define(&key()?, &value()?)
        .map_err(|e| format!("{e:?}"))?;
    let Some((k, v)) = extra else {
        return Ok(spec);
    };
    let k = AttributeKey::try_from(k).map_err(|e| format!("{e:?}"))?;
    let v = AttributeValue::try_from(v).map_err(|e| format!("{e:?}"))?;
    spec.define(&k, &v).map_err(|e| format!("{e:?}"))
}
fn verifier() -> Result<AttributeVerifier, String> {
    AttributeVerifier::new()
        .require(&key()?, &value()?)
        .map_err(|e| format!("{e:?}"))
}
fn name(s: &str) -> Result<ServiceName, ServiceError> {
    ServiceName::new(s).map_err(|e| fail(s, "naming")(format!("{e:?}")))
}

/// Why a service of a run may not open, for the error message: the run's protocol version
/// against ours, or that no such run exists.
fn open_hint<S: iceoryx2::service::Service>(service_name: &str) -> String {
    let ours = format!(
        "this participant speaks protocol version {PROTOCOL_VERSION} with iceoryx2 {}",
        crate::messages::ICEORYX2_VERSION
    );
    let run = service_name
        .strip_prefix("clogsim/")
        .and_then(|r| r.split_once('/'))
        .and_then(|(id, _)| u64::from_str_radix(id, 16).ok());
    let Some(run_id) = run else {
        return ours;
    };
    match crate::discovery::protocol_version_of_run::<S>(run_id) {
        Ok(Some(v)) if v != PROTOCOL_VERSION.to_string() => format!(
            "run {run_id:016x} speaks protocol version {v}, {ours}: use a participant of version {v}"
        ),
        Ok(Some(_)) => format!(
            "run {run_id:016x} speaks protocol version {PROTOCOL_VERSION} too: the message types differ, or the peer's iceoryx2 is not {} exactly",
            crate::messages::ICEORYX2_VERSION
        ),
        Ok(None) => format!(
            "no run {run_id:016x} on this machine: check the run id `clogsim run` printed, and that it is still running"
        ),
        Err(_) => ours,
    }
}

/// Whether services are created (coordinator) or opened (participant).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Create the services (the coordinator, before it starts participants).
    Create,
    /// Open existing services (a participant), requiring the protocol version attribute.
    Open,
}

macro_rules! pubsub {
    ($node:expr, $side:expr, $name:expr, $builder:expr) => {{
        let n = $name;
        let b = $builder($node.service_builder(&name(&n)?));
        match $side {
            Side::Create => {
                let spec = specifier().map_err(fail(&n, "defining attributes"))?;
                b.create_with_attributes(&spec)
                    .map_err(|e| fail(&n, "create")(format!("{e:?}")))?
            }
            Side::Open => {
                let ver = verifier().map_err(fail(&n, "requiring attributes"))?;
                b.open_with_attributes(&ver)
                    .map_err(|e| fail(&n, "open")(format!("{e:?} ({})", open_hint::<S>(&n))))?
            }
        }
    }};
}

/// The scene service (coordinator → participants and observers): the scene text with a
/// [`Header`] of kind `Scene`, kept as history 1 for late subscribers. The fluid's side creates it,
/// the membrane's and the observers' open it, with this one configuration.
fn scene_service<S: iceoryx2::service::Service>(
    node: &Node<S>,
    side: Side,
    n: String,
) -> Result<PubSub<S, [u8], Header>, ServiceError> {
    Ok(pubsub!(
        node,
        side,
        n,
        |b: iceoryx2::service::builder::Builder<S>| b
            .publish_subscribe::<[u8]>()
            .user_header::<Header>()
            .max_publishers(1)
            .max_subscribers(8)
            .history_size(1)
            .subscriber_max_buffer_size(1)
    ))
}

/// A participant's command service (coordinator → participant): one publisher, a buffer of 8.
fn command_service<S: iceoryx2::service::Service>(
    node: &Node<S>,
    side: Side,
    n: String,
) -> Result<PubSub<S, Command, ()>, ServiceError> {
    Ok(pubsub!(
        node,
        side,
        n,
        |b: iceoryx2::service::builder::Builder<S>| b
            .publish_subscribe::<Command>()
            .max_publishers(1)
            .max_subscribers(2)
            .subscriber_max_buffer_size(8)
    ))
}

/// A participant's status service (participant → coordinator and observers) carrying `St`
/// ([`FluidStatus`] or [`MembraneStatus`]): one publisher, a buffer of 32.
fn status_service<S: iceoryx2::service::Service, St: std::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<S>,
    side: Side,
    n: String,
) -> Result<PubSub<S, St, ()>, ServiceError> {
    Ok(pubsub!(
        node,
        side,
        n,
        |b: iceoryx2::service::builder::Builder<S>| b
            .publish_subscribe::<St>()
            .max_publishers(1)
            .max_subscribers(4)
            .subscriber_max_buffer_size(32)
    ))
}

impl<S: iceoryx2::service::Service> FluidServices<S> {
    /// Creates or opens the fluid services of run `run_id` on `node`.
    pub fn new(node: &Node<S>, run_id: u64, side: Side) -> Result<FluidServices<S>, ServiceError> {
        let names = ServiceNames::new(run_id);
        let scene = scene_service(node, side, names.scene())?;
        let command = command_service(node, side, names.fluid_command())?;
        let status = status_service::<S, FluidStatus>(node, side, names.fluid_status())?;
        let fields = pubsub!(
            node,
            side,
            names.fluid_fields(),
            |b: iceoryx2::service::builder::Builder<S>| b
                .publish_subscribe::<[f64]>()
                .user_header::<FieldHeader>()
                .max_publishers(1)
                .max_subscribers(2)
                .subscriber_max_buffer_size(1)
                .subscriber_max_borrowed_samples(1)
        );
        Ok(FluidServices {
            scene,
            command,
            status,
            fields,
            fluid_wake: event_service(node, side, names.fluid_wake())?,
            coordinator_wake: event_service(node, side, names.coordinator_wake())?,
        })
    }
}

/// An event service (wake-ups) of up to 4 notifiers and 2 listeners.
fn event_service<S: iceoryx2::service::Service>(
    node: &Node<S>,
    side: Side,
    n: String,
) -> Result<event::PortFactory<S>, ServiceError> {
    let b = node
        .service_builder(&name(&n)?)
        .event()
        .max_notifiers(4)
        .max_listeners(2);
    Ok(match side {
        Side::Create => {
            let spec = specifier().map_err(fail(&n, "defining attributes"))?;
            b.create_with_attributes(&spec)
                .map_err(|e| fail(&n, "create")(format!("{e:?}")))?
        }
        Side::Open => {
            let ver = verifier().map_err(fail(&n, "requiring attributes"))?;
            b.open_with_attributes(&ver)
                .map_err(|e| fail(&n, "open")(format!("{e:?} ({})", open_hint::<S>(&n))))?
        }
    })
}

/// The services between the coordinator and the membrane participant. The scene and
/// `coordinator/wake` are shared with [`FluidServices`], which creates them: these are always
/// opened (create the fluid services first).
pub struct MembraneServices<S: iceoryx2::service::Service> {
    /// Scene text (shared with the fluid).
    pub scene: PubSub<S, [u8], Header>,
    /// Commands to the membrane.
    pub command: PubSub<S, Command, ()>,
    /// Membrane status.
    pub status: PubSub<S, MembraneStatus, ()>,
    /// Capsule snapshots (positions then velocities).
    pub capsules: PubSub<S, [Vec3], NodeHeader>,
    /// Mesh topology of one capsule (history 1).
    pub topology: PubSub<S, [u32], TopologyHeader>,
    /// Capsules present, in array order (history 1).
    pub roster: PubSub<S, [u32], RosterHeader>,
    /// Wakes the membrane.
    pub membrane_wake: event::PortFactory<S>,
    /// Wakes the coordinator (shared with the fluid).
    pub coordinator_wake: event::PortFactory<S>,
}

impl<S: iceoryx2::service::Service> MembraneServices<S> {
    /// Creates or opens the membrane services of run `run_id` on `node`.
    pub fn new(
        node: &Node<S>,
        run_id: u64,
        side: Side,
    ) -> Result<MembraneServices<S>, ServiceError> {
        let names = ServiceNames::new(run_id);
        let scene = scene_service(node, Side::Open, names.scene())?;
        let command = command_service(node, side, names.membrane_command())?;
        let status = status_service::<S, MembraneStatus>(node, side, names.membrane_status())?;
        let capsules = pubsub!(
            node,
            side,
            names.membrane_capsules(),
            |b: iceoryx2::service::builder::Builder<S>| b
                .publish_subscribe::<[Vec3]>()
                .user_header::<NodeHeader>()
                .max_publishers(1)
                .max_subscribers(2)
                .subscriber_max_buffer_size(1)
                .subscriber_max_borrowed_samples(1)
        );
        let topology = pubsub!(
            node,
            side,
            names.membrane_topology(),
            |b: iceoryx2::service::builder::Builder<S>| b
                .publish_subscribe::<[u32]>()
                .user_header::<TopologyHeader>()
                .max_publishers(1)
                .max_subscribers(4)
                .history_size(1)
                .subscriber_max_buffer_size(1)
        );
        let roster = pubsub!(
            node,
            side,
            names.membrane_roster(),
            |b: iceoryx2::service::builder::Builder<S>| b
                .publish_subscribe::<[u32]>()
                .user_header::<RosterHeader>()
                .max_publishers(1)
                .max_subscribers(4)
                .history_size(1)
                .subscriber_max_buffer_size(1)
        );
        Ok(MembraneServices {
            scene,
            command,
            status,
            capsules,
            topology,
            roster,
            membrane_wake: event_service(node, side, names.membrane_wake())?,
            coordinator_wake: event_service(node, Side::Open, names.coordinator_wake())?,
        })
    }
}

/// The per-step node exchange between the fluid and the membrane. The wake-up events belong to
/// [`FluidServices`] and [`MembraneServices`] and are always opened (create those first).
pub struct ExchangeServices<S: iceoryx2::service::Service> {
    /// Node positions X and forces F of a step, membrane → fluid.
    pub nodes: PubSub<S, [Vec3], NodeHeader>,
    /// Fluid velocities u at the nodes of a step, fluid → membrane.
    pub velocities: PubSub<S, [Vec3], NodeHeader>,
    /// Wakes the fluid.
    pub fluid_wake: event::PortFactory<S>,
    /// Wakes the membrane.
    pub membrane_wake: event::PortFactory<S>,
}

impl<S: iceoryx2::service::Service> ExchangeServices<S> {
    /// Creates or opens the exchange services of run `run_id` on `node`.
    pub fn new(
        node: &Node<S>,
        run_id: u64,
        side: Side,
    ) -> Result<ExchangeServices<S>, ServiceError> {
        let names = ServiceNames::new(run_id);
        let array = |n: String| -> Result<PubSub<S, [Vec3], NodeHeader>, ServiceError> {
            Ok(pubsub!(
                node,
                side,
                n,
                |b: iceoryx2::service::builder::Builder<S>| b
                    .publish_subscribe::<[Vec3]>()
                    .user_header::<NodeHeader>()
                    .max_publishers(1)
                    .max_subscribers(2)
                    .subscriber_max_buffer_size(2)
                    .subscriber_max_borrowed_samples(1)
            ))
        };
        Ok(ExchangeServices {
            nodes: array(names.exchange_nodes())?,
            velocities: array(names.exchange_velocities())?,
            fluid_wake: event_service(node, Side::Open, names.fluid_wake())?,
            membrane_wake: event_service(node, Side::Open, names.membrane_wake())?,
        })
    }
}

/// Most observers one run's observables service serves at once.
pub const MAX_OBSERVERS: usize = 16;

/// The live observables of a run (docs/PROTOCOL.md, "Observables"): created by the
/// coordinator, opened by observers. History 1 (a late joiner gets the latest sample at once),
/// a buffer of 16 samples per observer with safe overflow (the oldest is dropped, the
/// publisher never waits). Opening requires only the protocol version.
pub fn observables_service<S: iceoryx2::service::Service>(
    node: &Node<S>,
    run_id: u64,
    side: Side,
) -> Result<PubSub<S, [f64], ObservablesHeader>, ServiceError> {
    let names = ServiceNames::new(run_id);
    Ok(pubsub!(
        node,
        side,
        names.observables(),
        observables_builder::<S>
    ))
}

/// Creates the observables service of run `run_id` (the coordinator), carrying besides the
/// protocol version the clock of its clog criterion, if it has one, as
/// [`CLOG_CLOCK_ATTRIBUTE`] = `clock` (`free-flow` or `flow`).
pub fn create_observables_service<S: iceoryx2::service::Service>(
    node: &Node<S>,
    run_id: u64,
    clock: Option<&str>,
) -> Result<PubSub<S, [f64], ObservablesHeader>, ServiceError> {
    let n = ServiceNames::new(run_id).observables();
    let spec = specifier_with(clock.map(|c| (CLOG_CLOCK_ATTRIBUTE, c)))
        .map_err(fail(&n, "defining attributes"))?;
    observables_builder(node.service_builder(&name(&n)?))
        .create_with_attributes(&spec)
        .map_err(|e| fail(&n, "create")(format!("{e:?}")))
}

fn observables_builder<S: iceoryx2::service::Service>(
    b: iceoryx2::service::builder::Builder<S>,
) -> iceoryx2::service::builder::publish_subscribe::Builder<[f64], ObservablesHeader, S> {
    b.publish_subscribe::<[f64]>()
        .user_header::<ObservablesHeader>()
        .max_publishers(1)
        .max_subscribers(MAX_OBSERVERS)
        .history_size(1)
        .subscriber_max_buffer_size(16)
        .subscriber_max_borrowed_samples(2)
        .enable_safe_overflow(true)
}

/// A node with the default configuration (no config file lookup, no warning) named `name`.
pub fn make_node<S: iceoryx2::service::Service>(node_name: &str) -> Result<Node<S>, ServiceError> {
    let n = NodeName::new(node_name)
        .map_err(|e| fail(node_name, "naming the node")(format!("{e:?}")))?;
    NodeBuilder::new()
        .name(&n)
        .config(&Config::default())
        .create::<S>()
        .map_err(|e| fail(node_name, "creating the node")(format!("{e:?}")))
}
