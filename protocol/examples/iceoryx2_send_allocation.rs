//! Diagnostic: how often does iceoryx2 allocate on the heap per sample sent and per sample
//! received? Counts with a global allocator over `SENDS` rounds of one `send_copy` and one
//! `receive` on a `u64` publish-subscribe service, and prints allocations per call.
//!
//! Measured with iceoryx2 0.10.0: 1 allocation per send, 0 per receive. To see where:
//!
//! ```sh
//! cargo build -p protocol --example iceoryx2_send_allocation
//! valgrind --tool=dhat --dhat-out-file=dhat.json target/debug/examples/iceoryx2_send_allocation
//! ```
//!
//! The one site whose block count equals `SENDS` is `ChunkMutSharedState::new`
//! (iceoryx2-0.10.0 `src/port/details/chunk_mut_shared_state.rs`), reached from
//! `SampleMutUninit::new` in every `loan_uninit`/`loan_slice_uninit`: each loaned sample gets a
//! 48-byte reference-counted shared state on the heap. docs/PROTOCOL.md has the details.

use iceoryx2::prelude::*;
use protocol::allocation_count::CountingAllocator;

#[global_allocator]
static COUNTER: CountingAllocator = CountingAllocator::new();

/// Rounds of one send and one receive.
const SENDS: usize = 1000;

fn main() -> Result<(), Box<dyn core::error::Error>> {
    let node = NodeBuilder::new().create::<ipc::Service>()?;
    let name = format!("clogsim-send-allocation-{}", std::process::id());
    let service = node
        .service_builder(&name.as_str().try_into()?)
        .publish_subscribe::<u64>()
        .open_or_create()?;
    let publisher = service.publisher_builder().create()?;
    let subscriber = service.subscriber_builder().create()?;
    // One warm-up round, so that lazily built state is not counted.
    publisher.send_copy(0)?;
    while subscriber.receive()?.is_some() {}

    let (mut in_send, mut in_receive, mut received) = (0usize, 0usize, 0usize);
    for i in 0..SENDS {
        let before = COUNTER.total();
        publisher.send_copy(i as u64)?;
        let sent = COUNTER.total();
        while let Some(sample) = subscriber.receive()? {
            received += usize::from(*sample == i as u64);
        }
        in_receive += COUNTER.total() - sent;
        in_send += sent - before;
    }
    let per = |n: usize| n as f64 / SENDS as f64;
    println!(
        "{SENDS} rounds, {received} samples received: {:.3} allocations per send_copy, {:.3} per receive",
        per(in_send),
        per(in_receive)
    );
    Ok(())
}
