//! The participant's control channel (`protocol::participant::ControlLink`) on real iceoryx2
//! services of a fluid run: commands in order and header-checked, statuses with the run's
//! header, a zero-length wait that returns, and no allocation of its own on the per-step path
//! (a counting global allocator; alone in this test binary with its one test, so that nothing
//! else is counted).

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use protocol::allocation_count::CountingAllocator;
use protocol::messages::{Action, Command, FluidStatus, Header, MessageKind, ParticipantState};
use protocol::participant::{ControlError, ControlLink, Liveness};
use protocol::services::{FluidServices, Side, make_node};

#[global_allocator]
static COUNTER: CountingAllocator = CountingAllocator::new();

fn allocations() -> usize {
    COUNTER.total()
}

fn command(run_id: u64, sequence: u64) -> Command {
    Command {
        header: Header::new(MessageKind::Command, run_id, sequence),
        action: Action::Advance as u32,
        target_step: sequence,
        sequence,
        ..Command::default()
    }
}

#[test]
fn commands_statuses_waits_and_their_allocations() {
    let run_id = 0x5eed_c0de_0000_0000 | u64::from(std::process::id());
    let node =
        make_node::<ipc::Service>(&format!("control-link-test-{run_id:016x}")).expect("node");
    let services =
        FluidServices::<ipc::Service>::new(&node, run_id, Side::Create).expect("services");
    let link = ControlLink::<ipc::Service, FluidStatus>::open(
        run_id,
        &services.status,
        &services.command,
        &services.fluid_wake,
        &services.coordinator_wake,
        Liveness::default(),
    )
    .expect("control link");
    // The coordinator's ends: a command publisher, a status subscriber and its wake-up.
    let commands = services
        .command
        .publisher_builder()
        .create()
        .expect("publisher");
    let status = services
        .status
        .subscriber_builder()
        .create()
        .expect("subscriber");
    let coordinator_wake = services
        .coordinator_wake
        .listener_builder()
        .create()
        .expect("listener");
    // The baseline: a bare iceoryx2 publisher of the same message on a service of its own
    // (iceoryx2 0.10 allocates once per send itself; the link must add nothing to that).
    let bare = node
        .service_builder(
            &format!("control-link-test-{run_id:016x}/bare")
                .as_str()
                .try_into()
                .expect("name"),
        )
        .publish_subscribe::<FluidStatus>()
        .open_or_create()
        .expect("bare service");
    let bare_publisher = bare.publisher_builder().create().expect("bare publisher");
    let _bare_subscriber = bare.subscriber_builder().create().expect("bare subscriber");

    // A zero-length wait returns at once, with and without a wake-up pending.
    let started = Instant::now();
    link.wait(Duration::ZERO).expect("zero wait");
    assert!(
        started.elapsed() < Duration::from_secs(1),
        "a zero wait blocked"
    );

    let (mut link_allocations, mut bare_allocations, mut command_and_wait_allocations) = (0, 0, 0);
    for round in 0..201u64 {
        let pending = round % 2 == 0;
        if pending {
            commands
                .send_copy(command(run_id, round + 1))
                .expect("command sent");
        }
        let a0 = allocations();
        let got = link.command().expect("command received");
        link.wait(Duration::ZERO).expect("wait");
        let a1 = allocations();
        link.send(ParticipantState::Advanced, |s| {
            s.header.step = round + 1;
            s.mass = 1.0;
        })
        .expect("status sent");
        let a2 = allocations();
        bare_publisher
            .send_copy(FluidStatus::default())
            .expect("bare send");
        let a3 = allocations();
        // Round 0 warms up what iceoryx2 sets up once.
        if round > 0 {
            command_and_wait_allocations += a1 - a0;
            link_allocations += a2 - a1;
            bare_allocations += a3 - a2;
        }
        assert_eq!(got.map(|c| c.sequence), pending.then_some(round + 1));
        let sample = status
            .receive()
            .expect("status received")
            .expect("a status per send");
        let s = *sample.payload();
        drop(sample);
        assert_eq!(
            s.header,
            Header::new(MessageKind::FluidStatus, run_id, round + 1)
        );
        assert_eq!(s.state, ParticipantState::Advanced as u32);
        assert!(coordinator_wake.try_wait(|_| {}).expect("coordinator wake") > 0);
    }
    assert_eq!(
        command_and_wait_allocations, 0,
        "command and wait allocated"
    );
    assert_eq!(
        link_allocations, bare_allocations,
        "the link's 200 sends allocated {link_allocations} times, a bare iceoryx2 send {bare_allocations}"
    );

    // A command of another run is refused by its header.
    commands
        .send_copy(command(run_id ^ 1, 7))
        .expect("command sent");
    match link.command() {
        Err(ControlError::Command(e)) => assert!(e.to_string().contains("run"), "{e}"),
        other => panic!("another run's command accepted: {other:?}"),
    }
    // `failed` carries its step and reason.
    link.report_failure(42, "unstable at step 42: capsule 3, volume");
    let sample = status
        .receive()
        .expect("status received")
        .expect("the failed status");
    assert_eq!(sample.payload().state, ParticipantState::Failed as u32);
    assert_eq!(sample.payload().header.step, 42);
    assert_eq!(
        protocol::messages::decode_message(&sample.payload().message),
        "unstable at step 42: capsule 3, volume"
    );
}
