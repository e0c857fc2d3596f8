//! [`Crc32`]: the checksum in the checkpoint trailer (the CRC-32 of zlib, slicing by 8).

/// CRC-32 (IEEE 802.3: reflected polynomial 0xEDB88320, initial value and final XOR
/// 0xFFFFFFFF; the CRC of zlib, gzip and PNG), slicing by 8 bytes.
#[derive(Debug, Clone)]
pub struct Crc32 {
    state: u32,
}

/// `TABLES[k][b]`: the CRC of byte b followed by k zero bytes.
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
