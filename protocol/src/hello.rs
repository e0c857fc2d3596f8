//! The text a participant puts in the `message` of its `hello` status: who it is, which
//! iceoryx2 it was built with, and its process id.
//!
//! Grammar (UTF-8, at most 256 bytes): fields separated by `;`, surrounding blanks ignored. The
//! first field is `<name> <version>`; every further field is `<key> <value>`. Keys defined:
//! `iceoryx2` (required: the iceoryx2 version the participant links, e.g. `0.10.0`) and `pid`
//! (optional: its process id, which lets the coordinator watch a participant it did not start).
//! Unknown keys are ignored, so later versions may add fields. Example:
//! `membrane-proc 0.1.0; iceoryx2 0.10.0; pid 4242`.

use crate::messages::ICEORYX2_VERSION;

/// What a participant says about itself in `hello`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Hello {
    /// Participant name (`fluid-proc`, `membrane_participant.py`, …).
    pub name: String,
    /// Its own version.
    pub version: String,
    /// The iceoryx2 version it uses; `None` if it did not say.
    pub iceoryx2: Option<String>,
    /// Its process id, if given.
    pub pid: Option<u32>,
}

/// Why a `hello` is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HelloError {
    /// The first field is not `<name> <version>`.
    #[error(
        "hello message `{text}` does not start with `<name> <version>` (docs/PROTOCOL.md, \"Handshake\")"
    )]
    Malformed {
        /// The text received.
        text: String,
    },
    /// No `iceoryx2` field.
    #[error(
        "{name} {version} did not say which iceoryx2 it uses: its hello message must carry `; iceoryx2 {ICEORYX2_VERSION}` (this run needs iceoryx2 {ICEORYX2_VERSION} exactly)"
    )]
    NoIceoryx2 {
        /// Participant name.
        name: String,
        /// Its version.
        version: String,
    },
    /// Another iceoryx2 version.
    #[error(
        "{name} {version} uses iceoryx2 {found}, this run needs iceoryx2 {ICEORYX2_VERSION} exactly (iceoryx2 peers must match to the patch version): rebuild or reinstall it against iceoryx2 {ICEORYX2_VERSION}"
    )]
    Iceoryx2 {
        /// Participant name.
        name: String,
        /// Its version.
        version: String,
        /// The version it announced.
        found: String,
    },
    /// A `pid` that is not a number.
    #[error("hello message `{text}`: `pid` must be a decimal process id")]
    Pid {
        /// The text received.
        text: String,
    },
}

impl Hello {
    /// This build's hello for a participant called `name` at `version`.
    pub fn ours(name: &str, version: &str) -> Hello {
        Hello {
            name: name.to_owned(),
            version: version.to_owned(),
            iceoryx2: Some(ICEORYX2_VERSION.to_owned()),
            pid: Some(std::process::id()),
        }
    }

    /// Parses a hello message (see the module docs); unknown keys are ignored.
    pub fn parse(text: &str) -> Result<Hello, HelloError> {
        let mut fields = text.split(';').map(str::trim);
        let first = fields.next().unwrap_or_default();
        let mut words = first.split_whitespace();
        let (Some(name), Some(version), None) = (words.next(), words.next(), words.next()) else {
            return Err(HelloError::Malformed {
                text: text.to_owned(),
            });
        };
        let mut hello = Hello {
            name: name.to_owned(),
            version: version.to_owned(),
            iceoryx2: None,
            pid: None,
        };
        for field in fields.filter(|f| !f.is_empty()) {
            let (key, value) = field.split_once(char::is_whitespace).unwrap_or((field, ""));
            match key {
                "iceoryx2" => hello.iceoryx2 = Some(value.trim().to_owned()),
                "pid" => {
                    hello.pid = Some(value.trim().parse().map_err(|_| HelloError::Pid {
                        text: text.to_owned(),
                    })?)
                }
                _ => {}
            }
        }
        Ok(hello)
    }

    /// Refuses a participant whose iceoryx2 is not exactly [`ICEORYX2_VERSION`].
    pub fn check_iceoryx2(&self) -> Result<(), HelloError> {
        match &self.iceoryx2 {
            None => Err(HelloError::NoIceoryx2 {
                name: self.name.clone(),
                version: self.version.clone(),
            }),
            Some(v) if v != ICEORYX2_VERSION => Err(HelloError::Iceoryx2 {
                name: self.name.clone(),
                version: self.version.clone(),
                found: v.clone(),
            }),
            Some(_) => Ok(()),
        }
    }

    /// `<name> <version>` (for records and messages).
    pub fn label(&self) -> String {
        format!("{} {}", self.name, self.version)
    }
}

impl std::fmt::Display for Hello {
    /// The message text, in the grammar [`Hello::parse`] reads.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} {}", self.name, self.version)?;
        if let Some(v) = &self.iceoryx2 {
            write!(f, "; iceoryx2 {v}")?;
        }
        if let Some(p) = self.pid {
            write!(f, "; pid {p}")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn our_hello_round_trips_and_passes() {
        let h = Hello::ours("fluid-proc", "0.1.0");
        let text = h.to_string();
        assert!(
            text.starts_with("fluid-proc 0.1.0; iceoryx2 0.10.0; pid "),
            "{text}"
        );
        let back = Hello::parse(&text).unwrap();
        assert_eq!(back, h);
        assert!(back.check_iceoryx2().is_ok());
    }

    #[test]
    fn unknown_keys_and_blanks_are_ignored() {
        let h = Hello::parse("  spring.py 2.3 ;iceoryx2   0.10.0;colour blue; ;pid 17 ").unwrap();
        assert_eq!(h.name, "spring.py");
        assert_eq!(h.version, "2.3");
        assert_eq!(h.iceoryx2.as_deref(), Some("0.10.0"));
        assert_eq!(h.pid, Some(17));
    }

    #[test]
    fn a_wrong_or_missing_iceoryx2_names_the_expected_version() {
        let old = Hello::parse("impostor 1.0; iceoryx2 0.9.3").unwrap();
        let e = old.check_iceoryx2().unwrap_err().to_string();
        assert!(
            e.contains("iceoryx2 0.9.3") && e.contains("needs iceoryx2 0.10.0"),
            "{e}"
        );
        let silent = Hello::parse("fluid-proc 0.1.0").unwrap();
        let e = silent.check_iceoryx2().unwrap_err().to_string();
        assert!(e.contains("did not say") && e.contains("0.10.0"), "{e}");
    }

    #[test]
    fn malformed_hellos_are_refused() {
        assert!(matches!(
            Hello::parse(""),
            Err(HelloError::Malformed { .. })
        ));
        assert!(matches!(
            Hello::parse("just-a-name"),
            Err(HelloError::Malformed { .. })
        ));
        assert!(matches!(
            Hello::parse("a b c; iceoryx2 0.10.0"),
            Err(HelloError::Malformed { .. })
        ));
        assert!(matches!(
            Hello::parse("a 1; iceoryx2 0.10.0; pid twelve"),
            Err(HelloError::Pid { .. })
        ));
    }

    #[test]
    fn the_pinned_iceoryx2_is_the_one_in_cargo_lock() {
        let lock = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../Cargo.lock"))
            .expect("read Cargo.lock");
        let entry = lock
            .split("[[package]]")
            .find(|p| p.contains("name = \"iceoryx2\"\n"))
            .expect("iceoryx2 in Cargo.lock");
        assert!(
            entry.contains(&format!("version = \"{ICEORYX2_VERSION}\"")),
            "Cargo.lock has {entry}, ICEORYX2_VERSION = {ICEORYX2_VERSION}"
        );
    }
}
