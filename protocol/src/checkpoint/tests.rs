use super::*;
use std::fs;
use std::path::Path;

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
