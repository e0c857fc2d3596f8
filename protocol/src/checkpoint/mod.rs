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

mod crc32;
mod error;
mod reader;
mod writer;

pub use crc32::Crc32;
pub use error::CheckpointError;
pub use reader::{Checkpoint, SectionInfo};
pub use writer::{CheckpointWriter, previous_path};

use std::fmt;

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

/// `len` rounded up to a multiple of 8.
fn padded(len: u64) -> u64 {
    len.div_ceil(8) * 8
}

/// 1..=max printable ASCII bytes (space to tilde).
fn valid_label(s: &str, max: usize) -> bool {
    !s.is_empty() && s.len() <= max && s.bytes().all(|b| (0x20..0x7f).contains(&b))
}

/// The little-endian u32 at byte `at` of `b` (the caller has checked that the 4 bytes exist).
fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().expect("4 bytes"))
}

/// The little-endian u64 at byte `at` of `b` (the caller has checked that the 8 bytes exist).
fn u64_at(b: &[u8], at: usize) -> u64 {
    u64::from_le_bytes(b[at..at + 8].try_into().expect("8 bytes"))
}

#[cfg(test)]
mod tests;
