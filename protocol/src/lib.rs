//! The clogsim contract: the scene format every participant reads, and the services and
//! message layouts through which participants and the coordinator talk.

pub mod allocation_count;
pub mod checkpoint;
pub mod discovery;
pub mod duct;
pub mod hello;
pub mod messages;
pub mod observables;
pub mod participant;
pub mod scene;
pub mod services;
pub mod status_message;
