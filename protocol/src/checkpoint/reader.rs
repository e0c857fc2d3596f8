//! [`Checkpoint`]: a checkpoint file read into memory and checked (magic, version, size,
//! CRC-32, labels) before anything is used, with typed views of its sections.

use super::{
    CheckpointError, Crc32, END_MARKER, Element, ElementType, FORMAT_VERSION, HEADER_LEN, MAGIC,
    NAME_LEN, SECTION_HEADER_LEN, TRAILER_LEN, padded, previous_path, u32_at, u64_at,
};
use std::fmt;
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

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

    /// [`scene_hash`](super::scene_hash) of the scene of the run that wrote it.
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

/// A NUL-padded label: 1+ printable ASCII bytes, then only NUL bytes.
fn label(field: &[u8]) -> Option<String> {
    let end = field.iter().position(|b| *b == 0).unwrap_or(field.len());
    let (text, pad) = field.split_at(end);
    (!text.is_empty()
        && text.iter().all(|b| (0x20..0x7f).contains(b))
        && pad.iter().all(|b| *b == 0))
    .then(|| String::from_utf8_lossy(text).into_owned())
}
