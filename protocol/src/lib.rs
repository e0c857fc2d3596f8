//! The clogsim contract: the scene format every participant reads, and the services and
//! message layouts through which participants and the coordinator talk.

pub mod checkpoint;
pub mod duct;
pub mod messages;
pub mod participant;
pub mod scene;
pub mod services;
