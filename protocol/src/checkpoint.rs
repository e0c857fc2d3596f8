//! Checkpoint files: the state of one participant after a step, so that a run stopped there can
//! be resumed and continue bit for bit as if it had never stopped.
//!
//! One file holds one participant's state (its *role*: [`ROLE_FLUID`], [`ROLE_MEMBRANE`], or the
//! role string of any other participant) as named arrays (*sections*) of f64, u32 or u64. The
//! format is a fixed little-endian layout, written and read without any library, so that a
//! participant in another language (or a Python script with `struct` and `numpy`) can write and
//! read it from this description alone.
//!
//! # Format, version 1
//!
//! All integers are little-endian; every section starts at an offset that is a multiple of 8, so
//! an array can be viewed in place (e.g. `numpy.frombuffer(data, "<f8", count, offset)`).
//!
//! Header, 64 bytes:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0  | 8  | magic: the ASCII bytes `CLOGCKPT` |
//! | 8  | 4  | format version, u32 = 1 ([`FORMAT_VERSION`]) |
//! | 12 | 4  | section count, u32 |
//! | 16 | 16 | role: 1–16 printable ASCII bytes (no NUL), padded with NUL bytes to 16 |
//! | 32 | 8  | run id, u64 (the run that wrote the file) |
//! | 40 | 8  | step, u64: the state is the one *after* this many steps |
//! | 48 | 8  | scene hash, u64: [`scene_hash`] (FNV-1a 64) of the scene TOML text of the run |
//! | 56 | 8  | file size in bytes, u64 (header, sections and trailer) |
//!
//! Then `section count` sections, one after the other. A section at offset `s`:
//!
//! | offset | size | field |
//! |---|---|---|
//! | s + 0  | 32 | name: 1–32 printable ASCII bytes (no NUL), padded with NUL bytes to 32 |
//! | s + 32 | 4  | element type, u32: 1 = f64 (IEEE 754 binary64), 2 = u32, 3 = u64 |
//! | s + 36 | 4  | reserved, u32 = 0 |
//! | s + 40 | 8  | element count n, u64 |
//! | s + 48 | n·size | the elements, little-endian (size 8 for f64 and u64, 4 for u32) |
//! |        | 0–7 | zero bytes up to the next multiple of 8 (only u32 sections of odd n need any) |
//!
//! so the next section starts at `s + 48 + ceil(n·size / 8)·8`. Section names are unique within
//! a file; their order carries no meaning.
//!
//! Trailer, the last 8 bytes of the file (offset `file size − 8`, right after the last section):
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 4 | end marker: the ASCII bytes `CEND` |
//! | 4 | 4 | CRC-32 (IEEE 802.3, as zlib's `crc32`) of every byte of the file before this field |
//!
//! In Python: `zlib.crc32(data[:-4]) == struct.unpack("<I", data[-4:])[0]`, and
//! [`scene_hash`] is
//! `h = 0xcbf29ce484222325; for b in text.encode(): h = ((h ^ b) * 0x100000001b3) % 2**64`.
//!
//! # Writing and restoring
//!
//! [`CheckpointWriter::write_atomically`] writes a temporary file beside the target, flushes it
//! to disk, renames it over the target and flushes the directory: after a crash the path holds
//! either the previous checkpoint or the new one, never a mixture. [`Checkpoint::read`] checks
//! magic, version, size and checksum before anything is used; [`Checkpoint::expect`] then checks
//! that the file belongs to the participant and the scene it is restored into. Every error
//! message names the file, what is wrong and what to do.

use std::fmt;
use std::fs::{self, File};
use std::io::{self, BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

/// The first 8 bytes of every checkpoint file.
pub const MAGIC: [u8; 8] = *b"CLOGCKPT";

/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;

/// The 4 bytes before the checksum at the end of every checkpoint file.
pub const END_MARKER: [u8; 4] = *b"CEND";

/// Bytes of the fixed header.
pub const HEADER_LEN: usize = 64;

/// Bytes of a section's header (name, element type, reserved, count).
pub const SECTION_HEADER_LEN: usize = 48;

/// Bytes of the trailer (end marker and CRC-32).
pub const TRAILER_LEN: usize = 8;

/// Longest role string (bytes).
pub const ROLE_LEN: usize = 16;

/// Longest section name (bytes).
pub const NAME_LEN: usize = 32;

/// Role of the fluid participant's checkpoints.
pub const ROLE_FLUID: &str = "fluid";

/// Role of the membrane participant's checkpoints.
pub const ROLE_MEMBRANE: &str = "membrane";

/// FNV-1a 64 of the scene TOML text (its UTF-8 bytes): stored in every checkpoint so that a
/// checkpoint cannot be restored into a run of another scene. Hash the exact text the run
/// recorded as its scene (the effective scene, overrides included).
pub fn scene_hash(text: &str) -> u64 {
    fnv1a64(text.as_bytes())
}

/// FNV-1a 64 of `bytes` (offset basis 0xcbf29ce484222325, prime 0x100000001b3).
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Type of the elements of a section.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ElementType {
    /// IEEE 754 binary64, code 1.
    F64 = 1,
    /// Unsigned 32-bit integer, code 2.
    U32 = 2,
    /// Unsigned 64-bit integer, code 3.
    U64 = 3,
}

impl ElementType {
    /// The element type of a code in the file.
    pub fn from_code(code: u32) -> Option<ElementType> {
        match code {
            1 => Some(ElementType::F64),
            2 => Some(ElementType::U32),
            3 => Some(ElementType::U64),
            _ => None,
        }
    }

    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            ElementType::F64 | ElementType::U64 => 8,
            ElementType::U32 => 4,
        }
    }
}

impl fmt::Display for ElementType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ElementType::F64 => "f64",
            ElementType::U32 => "u32",
            ElementType::U64 => "u64",
        })
    }
}

/// What can go wrong writing, reading or restoring a checkpoint. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Neither the checkpoint nor the one it replaced holds the step asked for.
    #[error(
        "no checkpoint of step {step}: {found}; the coordinator's checkpoint names step {step}: \
         resume from a complete set of checkpoint files (or restart the run)"
    )]
    NoCheckpointOfStep {
        /// The step asked for.
        step: u64,
        /// What each candidate file holds (or why it could not be read).
        found: String,
    },
    /// An I/O operation failed.
    #[error("checkpoint {}: cannot {action}: {source}{hint}", path.display())]
    Io {
        /// The checkpoint file.
        path: PathBuf,
        /// What was being done.
        action: String,
        /// What to check.
        hint: &'static str,
        /// The underlying error.
        source: io::Error,
    },
    /// The file is shorter than its content requires.
    #[error(
        "checkpoint {}: the file is truncated: it has {len} bytes but {what} needs {needed}; it was \
         not completely written or was cut off: restore an older checkpoint or restart the run",
        path.display()
    )]
    Truncated {
        /// The checkpoint file.
        path: PathBuf,
        /// Bytes in the file.
        len: u64,
        /// Bytes needed.
        needed: u64,
        /// What needs them.
        what: &'static str,
    },
    /// The file does not start with [`MAGIC`].
    #[error(
        "{} is not a clogsim checkpoint: it starts with {found:?} instead of \"CLOGCKPT\"; pass \
         the path of a checkpoint file",
        path.display()
    )]
    BadMagic {
        /// The file.
        path: PathBuf,
        /// Its first bytes, escaped.
        found: String,
    },
    /// The file is of another format version.
    #[error(
        "checkpoint {}: format version {found}, but this build reads version {supported}: restore \
         it with the clogsim version that wrote it, or restart the run",
        path.display()
    )]
    Version {
        /// The file.
        path: PathBuf,
        /// The version in the file.
        found: u32,
        /// The version this build reads.
        supported: u32,
    },
    /// The stored CRC-32 does not match the content.
    #[error(
        "checkpoint {}: checksum mismatch (stored CRC-32 {stored:08x}, computed {computed:08x}): \
         the file is corrupted; restore an older checkpoint or restart the run",
        path.display()
    )]
    Checksum {
        /// The file.
        path: PathBuf,
        /// The CRC-32 in the trailer.
        stored: u32,
        /// The CRC-32 of the content.
        computed: u32,
    },
    /// The checksum is right but the layout is not (a writer that does not follow the format).
    #[error(
        "checkpoint {}: malformed at byte {offset}: {what}; the program that wrote it does not \
         follow the checkpoint format (protocol/src/checkpoint.rs)",
        path.display()
    )]
    Malformed {
        /// The file.
        path: PathBuf,
        /// Byte offset of the problem.
        offset: u64,
        /// What is wrong.
        what: String,
    },
    /// The file is another participant's checkpoint.
    #[error(
        "checkpoint {}: it holds the state of the `{found}` participant, not of `{expected}`: pass \
         the `{expected}` checkpoint of the run",
        path.display()
    )]
    WrongRole {
        /// The file.
        path: PathBuf,
        /// The role in the file.
        found: String,
        /// The role restoring it.
        expected: String,
    },
    /// The file was written for another scene.
    #[error(
        "checkpoint {}: the checkpoint was written for another scene (scene hash {found:016x}, \
         this run's scene {expected:016x}): resume with the exact scene it was written with \
         (same file and --set overrides), or start the run anew",
        path.display()
    )]
    SceneMismatch {
        /// The file.
        path: PathBuf,
        /// The scene hash in the file.
        found: u64,
        /// The scene hash of the run restoring it.
        expected: u64,
    },
    /// The file was written by another run.
    #[error(
        "checkpoint {}: written by run {found:016x}, not by run {expected:016x}: pass a checkpoint \
         of that run",
        path.display()
    )]
    RunId {
        /// The file.
        path: PathBuf,
        /// The run id in the file.
        found: u64,
        /// The run id expected.
        expected: u64,
    },
    /// A section the participant needs is not in the file.
    #[error(
        "checkpoint {}: no section `{name}` (the file has: {present}); it was not written by this \
         version of the `{role}` participant: restore a matching checkpoint or restart the run",
        path.display()
    )]
    MissingSection {
        /// The file.
        path: PathBuf,
        /// The missing section.
        name: String,
        /// The file's role.
        role: String,
        /// The sections present, comma-separated.
        present: String,
    },
    /// A section holds another element type.
    #[error(
        "checkpoint {}: section `{name}` holds {found} elements, expected {expected}; it was not \
         written by this version of the participant: restore a matching checkpoint or restart",
        path.display()
    )]
    SectionType {
        /// The file.
        path: PathBuf,
        /// The section.
        name: String,
        /// Its element type.
        found: ElementType,
        /// The type expected.
        expected: ElementType,
    },
    /// A section holds another number of elements.
    #[error(
        "checkpoint {}: section `{name}` has {found} elements, expected {expected}: {hint}",
        path.display()
    )]
    SectionLength {
        /// The file.
        path: PathBuf,
        /// The section.
        name: String,
        /// Its element count.
        found: u64,
        /// The count expected.
        expected: u64,
        /// What it means and what to do.
        hint: String,
    },
    /// The file is well-formed but cannot be restored into this participant's set-up.
    #[error("checkpoint {}: cannot restore: {what}", path.display())]
    Incompatible {
        /// The file.
        path: PathBuf,
        /// What does not match, and what to do.
        what: String,
    },
}

/// An element type a section can hold: f64, u32 or u64.
pub trait Element: Copy + sealed::Sealed + 'static {
    /// The type's code in the file.
    const TYPE: ElementType;
}

impl Element for f64 {
    const TYPE: ElementType = ElementType::F64;
}
impl Element for u32 {
    const TYPE: ElementType = ElementType::U32;
}
impl Element for u64 {
    const TYPE: ElementType = ElementType::U64;
}

mod sealed {
    /// Only f64, u32 and u64: plain numbers without padding, valid for every bit pattern.
    pub trait Sealed {
        /// The little-endian bytes of one element.
        fn le_bytes(self, out: &mut Vec<u8>);
        /// Converts a value read as little-endian bytes in native order to the native value.
        fn le_to_native(&mut self);
    }
    impl Sealed for f64 {
        fn le_bytes(self, out: &mut Vec<u8>) {
            out.extend_from_slice(&self.to_le_bytes());
        }
        fn le_to_native(&mut self) {
            *self = f64::from_bits(u64::from_le(self.to_bits()));
        }
    }
    impl Sealed for u32 {
        fn le_bytes(self, out: &mut Vec<u8>) {
            out.extend_from_slice(&self.to_le_bytes());
        }
        fn le_to_native(&mut self) {
            *self = u32::from_le(*self);
        }
    }
    impl Sealed for u64 {
        fn le_bytes(self, out: &mut Vec<u8>) {
            out.extend_from_slice(&self.to_le_bytes());
        }
        fn le_to_native(&mut self) {
            *self = u64::from_le(*self);
        }
    }
}

/// The little-endian bytes of a slice of elements: the slice's own memory on little-endian
/// machines (no copy), a converted copy otherwise.
fn le_bytes<T: Element>(data: &[T]) -> std::borrow::Cow<'_, [u8]> {
    if cfg!(target_endian = "little") {
        // SAFETY: T is f64, u32 or u64 (sealed): no padding, so every byte of the slice is
        // initialised; u8 has alignment 1; the length is the slice's size in bytes.
        let bytes = unsafe {
            std::slice::from_raw_parts(data.as_ptr() as *const u8, std::mem::size_of_val(data))
        };
        std::borrow::Cow::Borrowed(bytes)
    } else {
        let mut out = Vec::with_capacity(std::mem::size_of_val(data));
        for x in data {
            x.le_bytes(&mut out);
        }
        std::borrow::Cow::Owned(out)
    }
}

/// One section to write: its data is the concatenation of `parts`.
struct SectionOut<'a> {
    name: String,
    element: ElementType,
    count: u64,
    parts: Vec<std::borrow::Cow<'a, [u8]>>,
}

/// Builds a checkpoint from borrowed arrays and writes it (see the [module docs](self) for the
/// format). The arrays are not copied: each is written with one `write` call.
///
/// ```no_run
/// use protocol::checkpoint::{CheckpointWriter, ROLE_MEMBRANE, scene_hash};
/// let positions = vec![0.0f64; 3 * 642];
/// let mut w = CheckpointWriter::new(ROLE_MEMBRANE, 7, 1000, scene_hash("[run]\nsteps = 10\n"));
/// w.section_f64("positions", &positions).section_u64("capsule_ids", &[0, 1]);
/// w.write_atomically(std::path::Path::new("out/membrane.ckpt")).unwrap();
/// ```
pub struct CheckpointWriter<'a> {
    role: String,
    run_id: u64,
    step: u64,
    scene_hash: u64,
    sections: Vec<SectionOut<'a>>,
}

impl<'a> CheckpointWriter<'a> {
    /// A checkpoint of participant `role` in run `run_id` after `step` steps, for the scene of
    /// hash `scene_hash` ([`scene_hash`]).
    ///
    /// # Panics
    /// If `role` is empty, longer than [`ROLE_LEN`] bytes or not printable ASCII (a programming
    /// error: roles are constants).
    pub fn new(role: &str, run_id: u64, step: u64, scene_hash: u64) -> CheckpointWriter<'a> {
        assert!(
            valid_label(role, ROLE_LEN),
            "checkpoint role {role:?} must be 1-{ROLE_LEN} printable ASCII bytes"
        );
        CheckpointWriter {
            role: role.to_string(),
            run_id,
            step,
            scene_hash,
            sections: Vec::new(),
        }
    }

    /// Adds a section of f64 values.
    ///
    /// # Panics
    /// If `name` is empty, longer than [`NAME_LEN`] bytes, not printable ASCII, or already used.
    pub fn section_f64(&mut self, name: &str, data: &'a [f64]) -> &mut Self {
        self.section(name, [data])
    }

    /// Adds a section of u32 values (panics as [`Self::section_f64`]).
    pub fn section_u32(&mut self, name: &str, data: &'a [u32]) -> &mut Self {
        self.section(name, [data])
    }

    /// Adds a section of u64 values (panics as [`Self::section_f64`]).
    pub fn section_u64(&mut self, name: &str, data: &'a [u64]) -> &mut Self {
        self.section(name, [data])
    }

    /// Adds a section whose elements are the concatenation of `parts` (e.g. the rows of a
    /// padded array, written without first copying them together); panics as
    /// [`Self::section_f64`].
    pub fn section<T: Element>(
        &mut self,
        name: &str,
        parts: impl IntoIterator<Item = &'a [T]>,
    ) -> &mut Self {
        assert!(
            valid_label(name, NAME_LEN),
            "checkpoint section name {name:?} must be 1-{NAME_LEN} printable ASCII bytes"
        );
        assert!(
            self.sections.iter().all(|s| s.name != name),
            "checkpoint section `{name}` added twice"
        );
        let mut count = 0u64;
        let parts = parts
            .into_iter()
            .map(|p| {
                count += p.len() as u64;
                le_bytes(p)
            })
            .collect();
        self.sections.push(SectionOut {
            name: name.to_string(),
            element: T::TYPE,
            count,
            parts,
        });
        self
    }

    /// Size of the file in bytes.
    pub fn file_len(&self) -> u64 {
        let sections: u64 = self
            .sections
            .iter()
            .map(|s| (SECTION_HEADER_LEN as u64) + padded(s.count * s.element.size() as u64))
            .sum();
        (HEADER_LEN + TRAILER_LEN) as u64 + sections
    }

    /// Writes the file to `out` (no flush): header, sections, trailer.
    pub fn write_to(&self, out: &mut impl Write) -> io::Result<()> {
        let mut crc = Crc32::new();
        let mut put = |out: &mut dyn Write, bytes: &[u8]| -> io::Result<()> {
            crc.update(bytes);
            out.write_all(bytes)
        };
        let mut header = [0u8; HEADER_LEN];
        header[0..8].copy_from_slice(&MAGIC);
        header[8..12].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
        header[12..16].copy_from_slice(&(self.sections.len() as u32).to_le_bytes());
        header[16..16 + self.role.len()].copy_from_slice(self.role.as_bytes());
        header[32..40].copy_from_slice(&self.run_id.to_le_bytes());
        header[40..48].copy_from_slice(&self.step.to_le_bytes());
        header[48..56].copy_from_slice(&self.scene_hash.to_le_bytes());
        header[56..64].copy_from_slice(&self.file_len().to_le_bytes());
        put(out, &header)?;
        for s in &self.sections {
            let mut h = [0u8; SECTION_HEADER_LEN];
            h[..s.name.len()].copy_from_slice(s.name.as_bytes());
            h[32..36].copy_from_slice(&(s.element as u32).to_le_bytes());
            h[40..48].copy_from_slice(&s.count.to_le_bytes());
            put(out, &h)?;
            for p in &s.parts {
                put(out, p)?;
            }
            let len = s.count * s.element.size() as u64;
            let pad = (padded(len) - len) as usize;
            put(out, &[0u8; 8][..pad])?;
        }
        put(out, &END_MARKER)?;
        out.write_all(&crc.finish().to_le_bytes())
    }

    /// The file's bytes (for tests and small checkpoints).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut v = Vec::with_capacity(self.file_len() as usize);
        self.write_to(&mut v)
            .expect("writing to memory cannot fail");
        v
    }

    /// Writes the checkpoint to `path` so that a crash leaves either the old file or the new
    /// one: a temporary file in the same directory is written, flushed to disk (fsync), renamed
    /// over `path`, and the directory is flushed. Returns the file size in bytes.
    pub fn write_atomically(&self, path: &Path) -> Result<u64, CheckpointError> {
        self.write_replacing(path, None)
    }

    /// Like [`CheckpointWriter::write_atomically`], but the file at `path`, if any, is kept as
    /// [`previous_path`]`(path)` (replacing the one kept before): the new file is written and
    /// flushed first, then the old one is renamed aside, then the new one into place. A crash at
    /// any point leaves the newest complete checkpoint at `path` or at the previous path, and the
    /// one before it at the previous path — what [`Checkpoint::read_of_step`] needs to find the
    /// step the coordinator's bookkeeping names when a crash came between the participants'
    /// writes and the coordinator's.
    pub fn write_keeping_previous(&self, path: &Path) -> Result<u64, CheckpointError> {
        self.write_replacing(path, Some(&previous_path(path)))
    }

    fn write_replacing(
        &self,
        path: &Path,
        previous: Option<&Path>,
    ) -> Result<u64, CheckpointError> {
        static SERIAL: AtomicU64 = AtomicU64::new(0);
        let err = |action: String, hint: &'static str| {
            move |source| CheckpointError::Io {
                path: path.to_path_buf(),
                action,
                hint,
                source,
            }
        };
        let space = "; check that the directory exists, is writable and has free space";
        let Some(file_name) = path.file_name() else {
            return Err(err(
                "write it".into(),
                ": give a file path, not a directory",
            )(io::Error::new(
                io::ErrorKind::InvalidInput,
                "the path has no file name",
            )));
        };
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        let tmp = dir.join(format!(
            ".{}.tmp-{}-{}",
            file_name.to_string_lossy(),
            std::process::id(),
            SERIAL.fetch_add(1, Ordering::Relaxed)
        ));
        let tmp_name = tmp.display().to_string();
        let written = (|| {
            let file = File::create(&tmp)
                .map_err(err(format!("create the temporary file {tmp_name}"), space))?;
            let mut w = BufWriter::with_capacity(1 << 16, file);
            self.write_to(&mut w)
                .map_err(err(format!("write the temporary file {tmp_name}"), space))?;
            let file = w.into_inner().map_err(|e| {
                err(format!("write the temporary file {tmp_name}"), space)(e.into_error())
            })?;
            file.sync_all().map_err(err(
                format!("flush the temporary file {tmp_name} to disk"),
                space,
            ))?;
            drop(file);
            if let Some(previous) = previous
                && path.exists()
            {
                fs::rename(path, previous).map_err(err(
                    format!("keep the checkpoint it replaces as {}", previous.display()),
                    space,
                ))?;
            }
            fs::rename(&tmp, path).map_err(err(
                format!("rename the temporary file {tmp_name} over it"),
                space,
            ))
        })();
        if let Err(e) = written {
            let _ = fs::remove_file(&tmp);
            return Err(e);
        }
        sync_dir(dir).map_err(err(
            format!("flush the directory {} to disk", dir.display()),
            "; the checkpoint is written but may not survive a power failure",
        ))?;
        remove_stale_temporaries(dir, &file_name.to_string_lossy());
        Ok(self.file_len())
    }
}

/// Where [`CheckpointWriter::write_keeping_previous`] keeps the checkpoint it replaces:
/// `<dir>/<stem>.previous.<ext>` beside `path` (`fluid.ckpt` → `fluid.previous.ckpt`).
pub fn previous_path(path: &Path) -> PathBuf {
    let stem = path
        .file_stem()
        .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    let name = match path.extension() {
        Some(ext) => format!("{stem}.previous.{}", ext.to_string_lossy()),
        None => format!("{stem}.previous"),
    };
    path.with_file_name(name)
}

/// Removes temporary files of `file_name` left in `dir` by writers of other processes that
/// stopped between creating and renaming them (a crash mid-checkpoint): `.<name>.tmp-<pid>-<n>`
/// with a pid other than ours. Best effort: a file that cannot be removed stays.
fn remove_stale_temporaries(dir: &Path, file_name: &str) {
    let prefix = format!(".{file_name}.tmp-");
    let ours = format!("{prefix}{}-", std::process::id());
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if name.starts_with(&prefix) && !name.starts_with(&ours) {
            let _ = fs::remove_file(entry.path());
        }
    }
}

#[cfg(unix)]
fn sync_dir(dir: &Path) -> io::Result<()> {
    File::open(dir)?.sync_all()
}

#[cfg(not(unix))]
fn sync_dir(_dir: &Path) -> io::Result<()> {
    Ok(())
}

/// `len` rounded up to a multiple of 8.
fn padded(len: u64) -> u64 {
    len.div_ceil(8) * 8
}

/// 1..=max printable ASCII bytes (space to tilde).
fn valid_label(s: &str, max: usize) -> bool {
    !s.is_empty() && s.len() <= max && s.bytes().all(|b| (0x20..0x7f).contains(&b))
}

/// One section of a file read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SectionInfo {
    /// Its name.
    pub name: String,
    /// Its element type.
    pub element: ElementType,
    /// Its element count.
    pub count: u64,
    /// Byte offset of its first element in the file.
    pub offset: u64,
}

/// A checkpoint file read into memory and checked (magic, version, size, checksum, layout).
pub struct Checkpoint {
    path: PathBuf,
    /// The file's bytes in 8-byte words (so that every section, at an offset that is a multiple
    /// of 8, can be viewed as its element type in place); elements are in native byte order.
    words: Vec<u64>,
    role: String,
    run_id: u64,
    step: u64,
    scene_hash: u64,
    sections: Vec<SectionInfo>,
}

impl fmt::Debug for Checkpoint {
    /// The header and the section list, not the data.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Checkpoint")
            .field("path", &self.path)
            .field("role", &self.role)
            .field("run_id", &self.run_id)
            .field("step", &self.step)
            .field("scene_hash", &self.scene_hash)
            .field("sections", &self.sections)
            .finish_non_exhaustive()
    }
}

impl Checkpoint {
    /// Reads and checks the checkpoint at `path`.
    pub fn read(path: &Path) -> Result<Checkpoint, CheckpointError> {
        let io_err = |action: &str| {
            let action = action.to_string();
            move |source| CheckpointError::Io {
                path: path.to_path_buf(),
                action,
                hint: "; check the path and that the file is readable",
                source,
            }
        };
        let mut file = File::open(path).map_err(io_err("open it"))?;
        let len = file.metadata().map_err(io_err("read its size"))?.len() as usize;
        let mut words = vec![0u64; len.div_ceil(8)];
        file.read_exact(&mut bytes_mut(&mut words)[..len])
            .map_err(io_err("read it"))?;
        Checkpoint::parse(path.to_path_buf(), words, len)
    }

    /// Reads the checkpoint of `step`: the file at `path`, or else the one it replaced
    /// ([`previous_path`]) — after a crash between the participants' checkpoint writes and the
    /// coordinator's, `path` may already hold a later step than the one the coordinator's
    /// bookkeeping names. Either file must pass every check of [`Checkpoint::read`].
    pub fn read_of_step(path: &Path, step: u64) -> Result<Checkpoint, CheckpointError> {
        let mut found = Vec::new();
        for candidate in [path.to_path_buf(), previous_path(path)] {
            if !candidate.exists() {
                found.push(format!("{} is absent", candidate.display()));
                continue;
            }
            match Checkpoint::read(&candidate) {
                Ok(c) if c.step() == step => return Ok(c),
                Ok(c) => found.push(format!("{} holds step {}", candidate.display(), c.step())),
                Err(e) => found.push(e.to_string()),
            }
        }
        Err(CheckpointError::NoCheckpointOfStep {
            step,
            found: found.join("; "),
        })
    }

    /// Reads the checkpoint a restore needs: with `step`, the file of that step
    /// ([`Checkpoint::read_of_step`]: `path` or the one it replaced); without, the file at
    /// `path` whatever step it holds. [`Checkpoint::path`] names the file that served.
    pub fn read_for(path: &Path, step: Option<u64>) -> Result<Checkpoint, CheckpointError> {
        match step {
            Some(step) => Checkpoint::read_of_step(path, step),
            None => Checkpoint::read(path),
        }
    }

    /// Checks the bytes of a checkpoint file; `path` only names it in messages.
    pub fn from_bytes(
        path: impl Into<PathBuf>,
        bytes: &[u8],
    ) -> Result<Checkpoint, CheckpointError> {
        let mut words = vec![0u64; bytes.len().div_ceil(8)];
        bytes_mut(&mut words)[..bytes.len()].copy_from_slice(bytes);
        Checkpoint::parse(path.into(), words, bytes.len())
    }

    fn parse(
        path: PathBuf,
        mut words: Vec<u64>,
        len: usize,
    ) -> Result<Checkpoint, CheckpointError> {
        let bytes = &bytes_of(&words)[..len];
        let truncated = |needed: usize, what: &'static str| CheckpointError::Truncated {
            path: path.clone(),
            len: len as u64,
            needed: needed as u64,
            what,
        };
        let head = &bytes[..len.min(8)];
        if head != &MAGIC[..head.len()] {
            return Err(CheckpointError::BadMagic {
                path,
                found: head.escape_ascii().to_string(),
            });
        }
        if len < 12 {
            return Err(truncated(12, "the format version"));
        }
        let version = u32_at(bytes, 8);
        if version != FORMAT_VERSION {
            return Err(CheckpointError::Version {
                path,
                found: version,
                supported: FORMAT_VERSION,
            });
        }
        if len < HEADER_LEN + TRAILER_LEN {
            return Err(truncated(
                HEADER_LEN + TRAILER_LEN,
                "the header and trailer",
            ));
        }
        let file_len = u64_at(bytes, 56);
        if (len as u64) < file_len {
            return Err(CheckpointError::Truncated {
                path,
                len: len as u64,
                needed: file_len,
                what: "the size recorded in its header",
            });
        }
        let malformed = |offset: usize, what: String| CheckpointError::Malformed {
            path: path.clone(),
            offset: offset as u64,
            what,
        };
        if len as u64 > file_len {
            return Err(malformed(
                file_len as usize,
                format!(
                    "{} bytes follow the end recorded in the header ({file_len} bytes)",
                    len as u64 - file_len
                ),
            ));
        }
        let trailer = len - TRAILER_LEN;
        if bytes[trailer..trailer + 4] != END_MARKER {
            return Err(malformed(
                trailer,
                format!(
                    "no end marker \"CEND\" (found {:?})",
                    bytes[trailer..trailer + 4].escape_ascii().to_string()
                ),
            ));
        }
        let stored = u32_at(bytes, trailer + 4);
        let mut crc = Crc32::new();
        crc.update(&bytes[..trailer + 4]);
        let computed = crc.finish();
        if stored != computed {
            return Err(CheckpointError::Checksum {
                path,
                stored,
                computed,
            });
        }
        let role = label(&bytes[16..32]).ok_or_else(|| {
            malformed(
                16,
                "the role is not 1-16 printable ASCII bytes padded with NUL".into(),
            )
        })?;
        let count = u32_at(bytes, 12) as usize;
        let mut sections: Vec<SectionInfo> = Vec::with_capacity(count.min(1024));
        let mut at = HEADER_LEN;
        for k in 0..count {
            if at + SECTION_HEADER_LEN > trailer {
                return Err(malformed(
                    at,
                    format!("the header announces {count} sections but the file ends after {k}"),
                ));
            }
            let h = &bytes[at..at + SECTION_HEADER_LEN];
            let name = label(&h[..NAME_LEN]).ok_or_else(|| {
                malformed(
                    at,
                    format!("section {k}'s name is not 1-32 printable ASCII bytes padded with NUL"),
                )
            })?;
            let code = u32_at(h, 32);
            let element = ElementType::from_code(code).ok_or_else(|| {
                malformed(
                    at + 32,
                    format!("section `{name}` has the unknown element type {code} (1 = f64, 2 = u32, 3 = u64)"),
                )
            })?;
            if u32_at(h, 36) != 0 {
                return Err(malformed(
                    at + 36,
                    format!("section `{name}`: reserved field not 0"),
                ));
            }
            let n = u64_at(h, 40);
            let data = at + SECTION_HEADER_LEN;
            let room = (trailer - data) as u64;
            let size = n
                .checked_mul(element.size() as u64)
                .filter(|b| padded(*b) <= room)
                .ok_or_else(|| {
                    malformed(
                        at + 40,
                        format!(
                            "section `{name}` announces {n} {element} elements, more than the \
                             {room} bytes left before the trailer"
                        ),
                    )
                })?;
            if sections.iter().any(|s| s.name == name) {
                return Err(malformed(at, format!("section `{name}` appears twice")));
            }
            sections.push(SectionInfo {
                name,
                element,
                count: n,
                offset: data as u64,
            });
            at = data + padded(size) as usize;
        }
        if at != trailer {
            return Err(malformed(
                at,
                format!(
                    "{} bytes between the last of the {count} sections and the trailer",
                    trailer - at
                ),
            ));
        }
        let (run_id, step, scene_hash) = (u64_at(bytes, 32), u64_at(bytes, 40), u64_at(bytes, 48));
        if cfg!(target_endian = "big") {
            for s in &sections {
                match s.element {
                    ElementType::F64 => swap_section::<f64>(&mut words, s),
                    ElementType::U32 => swap_section::<u32>(&mut words, s),
                    ElementType::U64 => swap_section::<u64>(&mut words, s),
                }
            }
        }
        Ok(Checkpoint {
            path,
            words,
            role,
            run_id,
            step,
            scene_hash,
            sections,
        })
    }

    /// The file read.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The participant whose state this is.
    pub fn role(&self) -> &str {
        &self.role
    }

    /// The run that wrote it.
    pub fn run_id(&self) -> u64 {
        self.run_id
    }

    /// The step after which the state was taken.
    pub fn step(&self) -> u64 {
        self.step
    }

    /// [`scene_hash`] of the scene of the run that wrote it.
    pub fn scene_hash(&self) -> u64 {
        self.scene_hash
    }

    /// The sections, in file order.
    pub fn sections(&self) -> &[SectionInfo] {
        &self.sections
    }

    /// Checks that the file is a checkpoint of participant `role` written for the scene of hash
    /// `scene_hash`.
    pub fn expect(&self, role: &str, scene_hash: u64) -> Result<(), CheckpointError> {
        if self.role != role {
            return Err(CheckpointError::WrongRole {
                path: self.path.clone(),
                found: self.role.clone(),
                expected: role.to_string(),
            });
        }
        if self.scene_hash != scene_hash {
            return Err(CheckpointError::SceneMismatch {
                path: self.path.clone(),
                found: self.scene_hash,
                expected: scene_hash,
            });
        }
        Ok(())
    }

    /// Checks that the file was written by run `run_id`.
    pub fn expect_run_id(&self, run_id: u64) -> Result<(), CheckpointError> {
        if self.run_id != run_id {
            return Err(CheckpointError::RunId {
                path: self.path.clone(),
                found: self.run_id,
                expected: run_id,
            });
        }
        Ok(())
    }

    /// The f64 section `name`.
    pub fn f64(&self, name: &str) -> Result<&[f64], CheckpointError> {
        self.get(name)
    }

    /// The u32 section `name`.
    pub fn u32(&self, name: &str) -> Result<&[u32], CheckpointError> {
        self.get(name)
    }

    /// The u64 section `name`.
    pub fn u64(&self, name: &str) -> Result<&[u64], CheckpointError> {
        self.get(name)
    }

    /// The section `name` of element type `T`, which must have exactly `count` elements;
    /// `meaning` ends the message otherwise (what the count is and what to do).
    pub fn get_exact<T: Element>(
        &self,
        name: &str,
        count: usize,
        meaning: &str,
    ) -> Result<&[T], CheckpointError> {
        let data = self.get::<T>(name)?;
        if data.len() != count {
            return Err(CheckpointError::SectionLength {
                path: self.path.clone(),
                name: name.to_string(),
                found: data.len() as u64,
                expected: count as u64,
                hint: meaning.to_string(),
            });
        }
        Ok(data)
    }

    /// The section `name` of element type `T`.
    pub fn get<T: Element>(&self, name: &str) -> Result<&[T], CheckpointError> {
        let Some(s) = self.sections.iter().find(|s| s.name == name) else {
            return Err(CheckpointError::MissingSection {
                path: self.path.clone(),
                name: name.to_string(),
                role: self.role.clone(),
                present: self
                    .sections
                    .iter()
                    .map(|s| format!("`{}`", s.name))
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        };
        if s.element != T::TYPE {
            return Err(CheckpointError::SectionType {
                path: self.path.clone(),
                name: name.to_string(),
                found: s.element,
                expected: T::TYPE,
            });
        }
        Ok(section_view(&self.words, s))
    }
}

/// The elements of section `s` in `words`.
fn section_view<'w, T: Element>(words: &'w [u64], s: &SectionInfo) -> &'w [T] {
    let bytes = bytes_of(words);
    let start = s.offset as usize;
    let len = s.count as usize * std::mem::size_of::<T>();
    let data = &bytes[start..start + len];
    // SAFETY: `data` lies inside `words` (checked by the slice above); it starts at a multiple of
    // 8 bytes from the u64-aligned start of `words` (every section offset is), so it is aligned
    // for T (f64, u32 or u64, alignment ≤ 8); its length is count·size_of::<T>(); and every bit
    // pattern is a valid T.
    unsafe { std::slice::from_raw_parts(data.as_ptr() as *const T, s.count as usize) }
}

/// Converts section `s` from little-endian to native order in place (big-endian machines).
fn swap_section<T: Element>(words: &mut [u64], s: &SectionInfo) {
    let start = s.offset as usize;
    let len = s.count as usize * std::mem::size_of::<T>();
    let data = &mut bytes_mut(words)[start..start + len];
    // SAFETY: as in `section_view`, with a unique borrow.
    let items =
        unsafe { std::slice::from_raw_parts_mut(data.as_mut_ptr() as *mut T, s.count as usize) };
    for x in items {
        x.le_to_native();
    }
}

fn bytes_of(words: &[u64]) -> &[u8] {
    // SAFETY: u64 has no padding; u8 has alignment 1; same memory, byte length.
    unsafe { std::slice::from_raw_parts(words.as_ptr() as *const u8, words.len() * 8) }
}

fn bytes_mut(words: &mut [u64]) -> &mut [u8] {
    // SAFETY: as in `bytes_of`; every byte pattern is a valid u64; the borrow is unique.
    unsafe { std::slice::from_raw_parts_mut(words.as_mut_ptr() as *mut u8, words.len() * 8) }
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

/// A NUL-padded label: 1+ printable ASCII bytes, then only NUL bytes.
fn label(field: &[u8]) -> Option<String> {
    let end = field.iter().position(|b| *b == 0).unwrap_or(field.len());
    let (text, pad) = field.split_at(end);
    (!text.is_empty()
        && text.iter().all(|b| (0x20..0x7f).contains(b))
        && pad.iter().all(|b| *b == 0))
    .then(|| String::from_utf8_lossy(text).into_owned())
}

/// CRC-32 (IEEE 802.3: reflected polynomial 0xEDB88320, initial value and final XOR
/// 0xFFFFFFFF; the CRC of zlib, gzip and PNG), slicing by 8 bytes.
#[derive(Debug, Clone)]
pub struct Crc32 {
    state: u32,
}

/// TABLES[k][b]: the CRC of byte b followed by k zero bytes.
const CRC_TABLES: [[u32; 256]; 8] = crc_tables();

const fn crc_tables() -> [[u32; 256]; 8] {
    let mut t = [[0u32; 256]; 8];
    let mut b = 0;
    while b < 256 {
        let mut c = b as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 {
                0xEDB8_8320 ^ (c >> 1)
            } else {
                c >> 1
            };
            k += 1;
        }
        t[0][b] = c;
        b += 1;
    }
    let mut k = 1;
    while k < 8 {
        let mut b = 0;
        while b < 256 {
            let prev = t[k - 1][b];
            t[k][b] = (prev >> 8) ^ t[0][(prev & 0xff) as usize];
            b += 1;
        }
        k += 1;
    }
    t
}

impl Default for Crc32 {
    fn default() -> Self {
        Crc32::new()
    }
}

impl Crc32 {
    /// The CRC of no bytes.
    pub fn new() -> Crc32 {
        Crc32 { state: !0 }
    }

    /// Appends `bytes`.
    pub fn update(&mut self, bytes: &[u8]) {
        let t = &CRC_TABLES;
        let mut c = self.state;
        let mut chunks = bytes.chunks_exact(8);
        for ch in &mut chunks {
            let a = u32::from_le_bytes([ch[0], ch[1], ch[2], ch[3]]) ^ c;
            let b = u32::from_le_bytes([ch[4], ch[5], ch[6], ch[7]]);
            c = t[7][(a & 0xff) as usize]
                ^ t[6][((a >> 8) & 0xff) as usize]
                ^ t[5][((a >> 16) & 0xff) as usize]
                ^ t[4][(a >> 24) as usize]
                ^ t[3][(b & 0xff) as usize]
                ^ t[2][((b >> 8) & 0xff) as usize]
                ^ t[1][((b >> 16) & 0xff) as usize]
                ^ t[0][(b >> 24) as usize];
        }
        for byte in chunks.remainder() {
            c = (c >> 8) ^ t[0][((c ^ *byte as u32) & 0xff) as usize];
        }
        self.state = c;
    }

    /// The CRC of the bytes appended so far.
    pub fn finish(&self) -> u32 {
        !self.state
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SCENE: &str = "[geometry]\nlength = 4\n";

    fn sample() -> (Vec<f64>, Vec<u32>, Vec<u64>) {
        let f: Vec<f64> = (0..1000)
            .map(|i| (i as f64 * 0.37).sin() * 1e-3 + 1.0 / 3.0)
            .collect();
        let mut f = f;
        f.extend([f64::NAN, -0.0, f64::INFINITY, f64::MIN_POSITIVE / 4.0]);
        (f, vec![1, 2, 3], vec![u64::MAX, 0, 42, 7])
    }

    fn writer<'a>(f: &'a [f64], u: &'a [u32], w: &'a [u64]) -> CheckpointWriter<'a> {
        let mut c = CheckpointWriter::new(ROLE_FLUID, 0xabcd, 1234, scene_hash(SCENE));
        c.section_f64("populations", f)
            .section_u32("odd_u32", u)
            .section_u64("ids", w)
            .section::<f64>("parts", [&f[..3], &f[10..12]])
            .section_f64("empty", &[]);
        c
    }

    /// Writes `bytes` to a fresh file and reads it back.
    fn read_bytes(dir: &Path, bytes: &[u8]) -> Result<Checkpoint, CheckpointError> {
        let p = dir.join("c.ckpt");
        fs::write(&p, bytes).unwrap();
        Checkpoint::read(&p)
    }

    #[test]
    fn crc32_and_fnv_match_the_reference_values() {
        let mut c = Crc32::new();
        c.update(b"123456789");
        assert_eq!(c.finish(), 0xCBF4_3926);
        // Split updates and lengths around the 8-byte stride give the same CRC.
        let data: Vec<u8> = (0..1000u32).map(|i| (i * 7 + 3) as u8).collect();
        let mut whole = Crc32::new();
        whole.update(&data);
        for split in [0, 1, 7, 8, 9, 500, 999] {
            let mut c = Crc32::new();
            c.update(&data[..split]);
            c.update(&data[split..]);
            assert_eq!(c.finish(), whole.finish(), "split at {split}");
        }
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn the_replaced_checkpoint_is_kept_and_found_by_its_step() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("membrane.ckpt");
        let previous = dir.path().join("membrane.previous.ckpt");
        assert_eq!(previous_path(&path), previous);
        let data = [1.0, 2.0];
        let write = |step: u64| {
            let mut w = CheckpointWriter::new(ROLE_MEMBRANE, 7, step, 42);
            w.section_f64("x", &data);
            w.write_keeping_previous(&path).unwrap();
        };
        write(100);
        assert!(!previous.exists(), "nothing to keep on the first write");
        write(200);
        write(300);
        let step_at = |p: &Path| Checkpoint::read(p).unwrap().step();
        assert_eq!((step_at(&path), step_at(&previous)), (300, 200));
        assert_eq!(Checkpoint::read_of_step(&path, 300).unwrap().path(), path);
        assert_eq!(
            Checkpoint::read_of_step(&path, 200).unwrap().path(),
            previous
        );
        // Step 100 was replaced twice: gone, and the error says what each file holds.
        let e = Checkpoint::read_of_step(&path, 100)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no checkpoint of step 100"), "{e}");
        assert!(e.contains("membrane.ckpt holds step 300"), "{e}");
        assert!(e.contains("membrane.previous.ckpt holds step 200"), "{e}");
        // A crash between renaming the old file aside and the new one into place: the current
        // path is missing, the previous one still serves.
        fs::remove_file(&path).unwrap();
        assert_eq!(Checkpoint::read_of_step(&path, 200).unwrap().step(), 200);
        let e = Checkpoint::read_of_step(&path, 300)
            .unwrap_err()
            .to_string();
        assert!(e.contains("is absent"), "{e}");
        // A damaged current file does not hide the previous one.
        write(400);
        fs::write(&path, b"CLOGCKPT garbage").unwrap();
        assert_eq!(Checkpoint::read_of_step(&path, 200).unwrap().step(), 200);
    }

    #[test]
    fn round_trip_preserves_every_bit() {
        let dir = tempfile::tempdir().unwrap();
        let (f, u, w) = sample();
        let c = writer(&f, &u, &w);
        let path = dir.path().join("fluid.ckpt");
        let len = c.write_atomically(&path).unwrap();
        assert_eq!(len, fs::metadata(&path).unwrap().len());
        assert_eq!(fs::read(&path).unwrap(), c.to_bytes());
        let r = Checkpoint::read(&path).unwrap();
        assert_eq!(r.role(), ROLE_FLUID);
        assert_eq!((r.run_id(), r.step()), (0xabcd, 1234));
        assert_eq!(r.scene_hash(), scene_hash(SCENE));
        r.expect(ROLE_FLUID, scene_hash(SCENE)).unwrap();
        r.expect_run_id(0xabcd).unwrap();
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(r.f64("populations").unwrap()), bits(&f));
        assert_eq!(r.u32("odd_u32").unwrap(), &u[..]);
        assert_eq!(r.u64("ids").unwrap(), &w[..]);
        assert_eq!(
            bits(r.f64("parts").unwrap()),
            bits(&[f[0], f[1], f[2], f[10], f[11]])
        );
        assert!(r.f64("empty").unwrap().is_empty());
        assert_eq!(r.get_exact::<u32>("odd_u32", 3, "").unwrap(), &u[..]);
        let names: Vec<_> = r.sections().iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["populations", "odd_u32", "ids", "parts", "empty"]);
        // No temporary file is left behind; overwriting replaces the old file; temporaries of
        // a writer that crashed before renaming (another pid) are cleaned up, other files kept.
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let stale = dir.path().join(format!(".{name}.tmp-999999999-0"));
        fs::write(&stale, b"half a checkpoint").unwrap();
        let unrelated = dir.path().join(".other.ckpt.tmp-999999999-0");
        fs::write(&unrelated, b"x").unwrap();
        let w2 = CheckpointWriter::new(ROLE_FLUID, 1, 2, 3);
        w2.write_atomically(&path).unwrap();
        assert_eq!(Checkpoint::read(&path).unwrap().step(), 2);
        assert!(!stale.exists(), "the stale temporary is removed");
        assert!(
            unrelated.exists(),
            "another file's temporary is not ours to remove"
        );
        fs::remove_file(&unrelated).unwrap();
        assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    /// The layout of the module docs, byte by byte.
    #[test]
    fn layout_is_the_documented_one() {
        let mut c = CheckpointWriter::new("membrane", 5, 6, 7);
        c.section_u32("a", &[9]).section_f64("b", &[1.5]);
        let b = c.to_bytes();
        assert_eq!(b.len(), 64 + (48 + 8) + (48 + 8) + 8);
        assert_eq!(c.file_len(), b.len() as u64);
        assert_eq!(&b[0..8], b"CLOGCKPT");
        assert_eq!(u32_at(&b, 8), 1);
        assert_eq!(u32_at(&b, 12), 2);
        assert_eq!(&b[16..32], b"membrane\0\0\0\0\0\0\0\0");
        assert_eq!((u64_at(&b, 32), u64_at(&b, 40), u64_at(&b, 48)), (5, 6, 7));
        assert_eq!(u64_at(&b, 56), b.len() as u64);
        assert_eq!(&b[64..66], b"a\0");
        assert_eq!(
            (u32_at(&b, 96), u32_at(&b, 100), u64_at(&b, 104)),
            (2, 0, 1)
        );
        assert_eq!(u32_at(&b, 112), 9);
        assert_eq!(u32_at(&b, 116), 0); // padding
        assert_eq!(&b[120..122], b"b\0");
        assert_eq!((u32_at(&b, 152), u64_at(&b, 160)), (1, 1));
        assert_eq!(f64::from_le_bytes(b[168..176].try_into().unwrap()), 1.5);
        assert_eq!(&b[176..180], b"CEND");
        let mut crc = Crc32::new();
        crc.update(&b[..180]);
        assert_eq!(u32_at(&b, 180), crc.finish());
    }

    #[test]
    fn truncated_files_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let (f, u, w) = sample();
        let b = writer(&f, &u, &w).to_bytes();
        for cut in [0, 5, 11, 40, 64, 200, b.len() / 2, b.len() - 1] {
            let e = read_bytes(dir.path(), &b[..cut]).unwrap_err();
            assert!(
                matches!(e, CheckpointError::Truncated { .. }),
                "cut {cut}: {e}"
            );
            let msg = e.to_string();
            assert!(msg.contains("c.ckpt") && msg.contains("truncated"), "{msg}");
            assert!(msg.contains("older checkpoint or restart"), "{msg}");
        }
    }

    #[test]
    fn a_flipped_bit_anywhere_is_refused() {
        let (f, u, w) = sample();
        let b = writer(&f, &u, &w).to_bytes();
        for at in [
            13,
            20,
            35,
            45,
            50,
            64,
            100,
            200,
            5000,
            b.len() - 9,
            b.len() - 1,
        ] {
            let mut bad = b.clone();
            bad[at] ^= 0x10;
            let e = Checkpoint::from_bytes("flip.ckpt", &bad).unwrap_err();
            assert!(
                matches!(e, CheckpointError::Checksum { .. }),
                "byte {at}: {e}"
            );
            assert!(
                e.to_string().contains("flip.ckpt: checksum mismatch"),
                "{e}"
            );
        }
        // Bytes that are read before the checksum is checked get their own diagnosis.
        let mut bad = b.clone();
        bad[0] = b'X';
        let e = Checkpoint::from_bytes("x.ckpt", &bad).unwrap_err();
        assert!(matches!(e, CheckpointError::BadMagic { .. }), "{e}");
        assert!(
            e.to_string().contains("x.ckpt is not a clogsim checkpoint"),
            "{e}"
        );
        let mut bad = b.clone();
        bad[b.len() - 6] ^= 1;
        let e = Checkpoint::from_bytes("x.ckpt", &bad).unwrap_err();
        assert!(matches!(e, CheckpointError::Malformed { .. }), "{e}");
        assert!(e.to_string().contains("no end marker"), "{e}");
        let mut longer = b.clone();
        longer.extend([0; 8]);
        let e = Checkpoint::from_bytes("x.ckpt", &longer).unwrap_err();
        assert!(e.to_string().contains("8 bytes follow the end"), "{e}");
    }

    #[test]
    fn other_files_and_versions_are_refused() {
        let e = Checkpoint::from_bytes("scene.toml", b"[run]\nsteps = 10\n").unwrap_err();
        assert!(matches!(e, CheckpointError::BadMagic { .. }), "{e}");
        let mut b = CheckpointWriter::new(ROLE_FLUID, 1, 2, 3).to_bytes();
        b[8..12].copy_from_slice(&7u32.to_le_bytes());
        let e = Checkpoint::from_bytes("v.ckpt", &b).unwrap_err();
        assert!(
            matches!(
                e,
                CheckpointError::Version {
                    found: 7,
                    supported: 1,
                    ..
                }
            ),
            "{e}"
        );
        let msg = e.to_string();
        assert!(
            msg.contains("version 7") && msg.contains("reads version 1"),
            "{msg}"
        );
        let e = Checkpoint::read(Path::new("/nonexistent/dir/f.ckpt")).unwrap_err();
        assert!(
            e.to_string()
                .contains("/nonexistent/dir/f.ckpt: cannot open it"),
            "{e}"
        );
        let e = CheckpointWriter::new(ROLE_FLUID, 1, 2, 3)
            .write_atomically(Path::new("/nonexistent/dir/f.ckpt"))
            .unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.starts_with("checkpoint /nonexistent/dir/f.ckpt: cannot create the temporary file"),
            "{msg}"
        );
        assert!(msg.contains("check that the directory exists"), "{msg}");
    }

    #[test]
    fn role_scene_run_and_sections_are_checked() {
        let (f, u, w) = sample();
        let b = writer(&f, &u, &w).to_bytes();
        let r = Checkpoint::from_bytes("run/fluid.ckpt", &b).unwrap();
        let e = r.expect(ROLE_MEMBRANE, scene_hash(SCENE)).unwrap_err();
        assert!(matches!(e, CheckpointError::WrongRole { .. }), "{e}");
        assert!(
            e.to_string()
                .contains("`fluid` participant, not of `membrane`"),
            "{e}"
        );
        let e = r
            .expect(ROLE_FLUID, scene_hash("[geometry]\nlength = 5\n"))
            .unwrap_err();
        assert!(matches!(e, CheckpointError::SceneMismatch { .. }), "{e}");
        assert!(
            e.to_string()
                .contains("the checkpoint was written for another scene"),
            "{e}"
        );
        let e = r.expect_run_id(1).unwrap_err();
        assert!(matches!(e, CheckpointError::RunId { .. }), "{e}");
        let e = r.f64("velocity").unwrap_err();
        assert!(matches!(e, CheckpointError::MissingSection { .. }), "{e}");
        assert!(
            e.to_string()
                .contains("no section `velocity` (the file has: `populations`"),
            "{e}"
        );
        let e = r.u64("populations").unwrap_err();
        assert!(
            e.to_string()
                .contains("section `populations` holds f64 elements, expected u64"),
            "{e}"
        );
        let e = r.get_exact::<u64>("ids", 5, "another lattice").unwrap_err();
        assert!(
            e.to_string()
                .contains("section `ids` has 4 elements, expected 5: another lattice"),
            "{e}"
        );
        for e in [
            r.expect(ROLE_MEMBRANE, 0).unwrap_err(),
            r.f64("velocity").unwrap_err(),
        ] {
            assert!(
                e.to_string().starts_with("checkpoint run/fluid.ckpt: "),
                "{e}"
            );
        }
    }

    #[test]
    fn malformed_layouts_with_a_valid_checksum_are_refused() {
        // Rewrite one field and fix the checksum: a writer that does not follow the format.
        let reseal = |mut b: Vec<u8>| {
            let n = b.len();
            let mut crc = Crc32::new();
            crc.update(&b[..n - 4]);
            b[n - 4..].copy_from_slice(&crc.finish().to_le_bytes());
            b
        };
        let mut c = CheckpointWriter::new(ROLE_FLUID, 1, 2, 3);
        c.section_u64("a", &[1, 2]);
        let good = c.to_bytes();
        let mut bad = good.clone();
        bad[96..100].copy_from_slice(&9u32.to_le_bytes());
        let e = Checkpoint::from_bytes("m.ckpt", &reseal(bad)).unwrap_err();
        assert!(e.to_string().contains("unknown element type 9"), "{e}");
        let mut bad = good.clone();
        bad[104..112].copy_from_slice(&3u64.to_le_bytes());
        let e = Checkpoint::from_bytes("m.ckpt", &reseal(bad)).unwrap_err();
        assert!(e.to_string().contains("announces 3 u64 elements"), "{e}");
        let mut bad = good.clone();
        bad[12..16].copy_from_slice(&2u32.to_le_bytes());
        let e = Checkpoint::from_bytes("m.ckpt", &reseal(bad)).unwrap_err();
        assert!(
            e.to_string()
                .contains("announces 2 sections but the file ends after 1"),
            "{e}"
        );
        let mut bad = good.clone();
        bad[16] = 0;
        let e = Checkpoint::from_bytes("m.ckpt", &reseal(bad)).unwrap_err();
        assert!(e.to_string().contains("the role is not"), "{e}");
    }

    #[test]
    #[should_panic(expected = "added twice")]
    fn duplicate_section_names_panic() {
        CheckpointWriter::new(ROLE_FLUID, 1, 2, 3)
            .section_u64("a", &[1])
            .section_u64("a", &[2]);
    }
}
