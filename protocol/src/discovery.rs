//! Finding the runs on this machine from iceoryx2's list of services: every run has a
//! `clogsim/<run id>/observables` service, each of its services carries the protocol
//! version it speaks as an attribute, and the observables of a run with a clog criterion also
//! the clock of that criterion.

use iceoryx2::prelude::*;
use iceoryx2::service::attribute::AttributeKey;

use crate::services::{CLOG_CLOCK_ATTRIBUTE, PROTOCOL_ATTRIBUTE, ServiceError, ServiceNames};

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
    Ok(list_runs_with_clocks::<S>()?
        .into_iter()
        .map(|(id, _)| id)
        .collect())
}

/// [`list_runs`], each run with the clock of its clog criterion read from the same listing
/// (see [`clog_clock_of_run`]; `None` for a run without one).
pub fn list_runs_with_clocks<S: iceoryx2::service::Service>()
-> Result<Vec<(u64, Option<String>)>, ServiceError> {
    let clock_key = AttributeKey::try_from(CLOG_CLOCK_ATTRIBUTE)
        .map_err(|e| ServiceError::iceoryx("clogsim/*/observables", "naming the attribute", e))?;
    let mut runs = Vec::new();
    S::list(&Config::default(), |details| {
        let s = &details.static_details;
        if let Some(id) = run_id_of(s.name().as_str(), "observables") {
            let clock = s
                .attributes()
                .key_value(&clock_key, 0)
                .map(|v| v.to_string());
            runs.push((id, clock));
        }
        CallbackProgression::Continue
    })
    .map_err(|e| ServiceError::iceoryx("clogsim/*/observables", "list", e))?;
    runs.sort_unstable_by_key(|(id, _)| *id);
    runs.dedup_by_key(|(id, _)| *id);
    Ok(runs)
}

/// The protocol version the services of run `run_id` carry (from its `scene` service), if
/// that run exists on this machine.
pub fn protocol_version_of_run<S: iceoryx2::service::Service>(
    run_id: u64,
) -> Result<Option<String>, ServiceError> {
    Ok(
        attribute_of_service::<S>(&ServiceNames::new(run_id).scene(), PROTOCOL_ATTRIBUTE)?
            .map(|v| v.unwrap_or_else(|| "none".to_owned())),
    )
}

/// The clock of run `run_id`'s clog criterion (`free-flow` or `flow`: the unit of τ in its
/// observables), from the [`CLOG_CLOCK_ATTRIBUTE`] of its `observables` service; `None` if the
/// run is not on this machine, has no clog criterion, or was started by a clogsim that did not
/// publish the attribute.
pub fn clog_clock_of_run<S: iceoryx2::service::Service>(
    run_id: u64,
) -> Result<Option<String>, ServiceError> {
    Ok(attribute_of_service::<S>(
        &ServiceNames::new(run_id).observables(),
        CLOG_CLOCK_ATTRIBUTE,
    )?
    .flatten())
}

/// The first value of attribute `key` of the service named `service`: `None` if no such
/// service is listed, `Some(None)` if it is listed without that attribute.
fn attribute_of_service<S: iceoryx2::service::Service>(
    service: &str,
    key: &str,
) -> Result<Option<Option<String>>, ServiceError> {
    let key = AttributeKey::try_from(key)
        .map_err(|e| ServiceError::iceoryx(service, "naming the attribute", e))?;
    let mut found = None;
    S::list(&Config::default(), |details| {
        if details.static_details.name().as_str() == service {
            found = Some(
                details
                    .static_details
                    .attributes()
                    .key_value(&key, 0)
                    .map(|v| v.to_string()),
            );
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    })
    .map_err(|e| ServiceError::iceoryx(service, "list", e))?;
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
        // Made by `observables_service`, the service has no clock: a pure-fluid run.
        assert_eq!(clog_clock_of_run::<ipc::Service>(run_id).unwrap(), None);
    }

    #[test]
    fn the_clock_of_a_runs_clog_criterion_is_listed_and_observers_open_without_it() {
        use crate::services::{Side, create_observables_service, make_node, observables_service};
        let run_id = 0xc10c_0000_0000_0000 | u64::from(std::process::id());
        let node = make_node::<ipc::Service>("discovery-clock-test").unwrap();
        let _obs = create_observables_service(&node, run_id, Some("flow")).unwrap();
        assert_eq!(
            clog_clock_of_run::<ipc::Service>(run_id)
                .unwrap()
                .as_deref(),
            Some("flow")
        );
        assert_eq!(clog_clock_of_run::<ipc::Service>(run_id ^ 1).unwrap(), None);
        assert!(
            list_runs_with_clocks::<ipc::Service>()
                .unwrap()
                .contains(&(run_id, Some("flow".to_owned())))
        );
        // An observer requires only the protocol version, so it opens a run with a clock (and
        // one started before the attribute existed) alike.
        let observer = make_node::<ipc::Service>("discovery-clock-observer").unwrap();
        observables_service(&observer, run_id, Side::Open).unwrap();
    }
}
