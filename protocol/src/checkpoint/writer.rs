//! [`CheckpointWriter`]: assembles a checkpoint file (header, sections, CRC-32 trailer; layout
//! in the module docs of [`super`]) and writes it atomically, optionally keeping the previous
//! one as [`previous_path`].

use super::{
    CheckpointError, Crc32, END_MARKER, Element, ElementType, FORMAT_VERSION, HEADER_LEN, MAGIC,
    NAME_LEN, ROLE_LEN, SECTION_HEADER_LEN, TRAILER_LEN, padded, valid_label,
};
use std::fs::{self, File};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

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

/// Builds a checkpoint from borrowed arrays and writes it (see the [module docs](super) for the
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
    /// hash `scene_hash` ([`scene_hash`](super::scene_hash)).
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
    /// one before it at the previous path — what
    /// [`Checkpoint::read_of_step`](super::Checkpoint::read_of_step) needs to find the step the
    /// coordinator's bookkeeping names when a crash came between the participants' writes and the
    /// coordinator's.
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
