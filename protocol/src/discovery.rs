//! Finding the runs on this machine from iceoryx2's list of services: every run has a
//! `clogsim/<run id>/observables` service, and each of its services carries the protocol
//! version it speaks as an attribute.

use iceoryx2::prelude::*;
use iceoryx2::service::attribute::AttributeKey;

use crate::services::{PROTOCOL_ATTRIBUTE, ServiceError, ServiceNames};

/// The run id in a service name `clogsim/<16 hex digits>/<suffix>`, if it is one.
pub fn run_id_of(service_name: &str, suffix: &str) -> Option<u64> {
    let rest = service_name.strip_prefix("clogsim/")?;
    let (id, tail) = rest.split_once('/')?;
    if tail != suffix || id.len() != 16 || !id.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    u64::from_str_radix(id, 16).ok()
}

/// Run ids of every run with an observables service on this machine, sorted. (A run that
/// crashed may leave its services behind until the next `clogsim` node cleans them up; check
/// the publisher's pid in the observables before trusting that a run is alive.)
pub fn list_runs<S: iceoryx2::service::Service>() -> Result<Vec<u64>, ServiceError> {
    let mut runs = Vec::new();
    S::list(&Config::default(), |details| {
        if let Some(id) = run_id_of(details.static_details.name().as_str(), "observables") {
            runs.push(id);
        }
        CallbackProgression::Continue
    })
    .map_err(|e| ServiceError::Iceoryx {
        service: "clogsim/*/observables".into(),
        action: "list",
        detail: format!("{e:?}"),
    })?;
    runs.sort_unstable();
    runs.dedup();
    Ok(runs)
}

/// The protocol version the services of run `run_id` carry (from its `scene` service), if
/// that run exists on this machine.
pub fn protocol_version_of_run<S: iceoryx2::service::Service>(
    run_id: u64,
) -> Result<Option<String>, ServiceError> {
    let scene = ServiceNames::new(run_id).scene();
    let key = AttributeKey::try_from(PROTOCOL_ATTRIBUTE).map_err(|e| ServiceError::Iceoryx {
        service: scene.clone(),
        action: "naming the attribute",
        detail: format!("{e:?}"),
    })?;
    let mut found = None;
    S::list(&Config::default(), |details| {
        if details.static_details.name().as_str() == scene {
            found = Some(
                details
                    .static_details
                    .attributes()
                    .key_value(&key, 0)
                    .map_or_else(|| "none".to_owned(), |v| v.to_string()),
            );
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    })
    .map_err(|e| ServiceError::Iceoryx {
        service: scene.clone(),
        action: "list",
        detail: format!("{e:?}"),
    })?;
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_ids_are_read_only_from_well_formed_names() {
        assert_eq!(
            run_id_of("clogsim/00000000000000ff/observables", "observables"),
            Some(255)
        );
        assert_eq!(
            run_id_of("clogsim/00000000000000ff/scene", "observables"),
            None
        );
        assert_eq!(run_id_of("clogsim/ff/observables", "observables"), None);
        assert_eq!(
            run_id_of("clogsim/00000000000000fg/observables", "observables"),
            None
        );
        assert_eq!(
            run_id_of("other/00000000000000ff/observables", "observables"),
            None
        );
        assert_eq!(
            run_id_of("clogsim/00000000000000ff/observables/x", "observables"),
            None
        );
    }

    #[test]
    fn a_created_run_is_listed_with_its_protocol_version() {
        use crate::services::{Side, make_node, observables_service};
        let run_id = 0x5eed_0000_0000_0000 | u64::from(std::process::id());
        let node = make_node::<ipc::Service>("discovery-test").unwrap();
        let _fluid = crate::services::FluidServices::new(&node, run_id, Side::Create).unwrap();
        let _obs = observables_service(&node, run_id, Side::Create).unwrap();
        assert!(list_runs::<ipc::Service>().unwrap().contains(&run_id));
        assert_eq!(
            protocol_version_of_run::<ipc::Service>(run_id).unwrap(),
            Some(crate::messages::PROTOCOL_VERSION.to_string())
        );
        assert_eq!(
            protocol_version_of_run::<ipc::Service>(run_id ^ 1).unwrap(),
            None
        );
    }
}
