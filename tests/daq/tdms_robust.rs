//! Untrusted uploads: no input may panic, hang or allocate without bound, and `read` of every
//! listed channel either errs or returns exactly `len` values.

use proptest::prelude::*;
use rrlab::trace::recording::Recording;
use rrlab::trace::tdms;

const META: u32 = 1 << 1;
const NEW_LIST: u32 = 1 << 2;
const RAW: u32 = 1 << 3;
const INTERLEAVED: u32 = 1 << 5;
const BIG: u32 = 1 << 6;

/// Little builder for TDMS segments in either byte order.
struct W {
    big: bool,
    out: Vec<u8>,
}

impl W {
    fn new(big: bool) -> Self {
        Self {
            big,
            out: Vec::new(),
        }
    }
    fn u32(&mut self, v: u32) -> &mut Self {
        let b = if self.big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        };
        self.out.extend_from_slice(&b);
        self
    }
    fn u64(&mut self, v: u64) -> &mut Self {
        let b = if self.big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        };
        self.out.extend_from_slice(&b);
        self
    }
    fn str(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32);
        self.out.extend_from_slice(s.as_bytes());
        self
    }
    fn f64_prop(&mut self, name: &str, v: f64) -> &mut Self {
        self.str(name).u32(10);
        let b = if self.big {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        };
        self.out.extend_from_slice(&b);
        self
    }
    fn str_prop(&mut self, name: &str, v: &str) -> &mut Self {
        self.str(name).u32(0x20).str(v)
    }
    fn std_index(&mut self, code: u32, n: u64) -> &mut Self {
        self.u32(20).u32(code).u32(1).u64(n)
    }
}

fn segment(toc: u32, big: bool, meta: &[u8], data: &[u8]) -> Vec<u8> {
    let mut w = W::new(big);
    w.out.extend_from_slice(b"TDSm");
    w.out
        .extend_from_slice(&(toc | if big { BIG } else { 0 }).to_le_bytes());
    w.u32(4713)
        .u64((meta.len() + data.len()) as u64)
        .u64(meta.len() as u64);
    w.out.extend_from_slice(meta);
    w.out.extend_from_slice(data);
    w.out
}

/// Contiguous f64 + i16 (linear scale), a second segment carrying the list over with one
/// index reused and a new u8 channel, then a raw-only segment.
fn contiguous(big: bool) -> Vec<u8> {
    let mut m = W::new(big);
    m.u32(4);
    m.str("/").u32(0xFFFF_FFFF).u32(0);
    m.str("/'G'").u32(0xFFFF_FFFF).u32(0);
    m.str("/'G'/'t'").std_index(10, 4).u32(2);
    m.str_prop("unit_string", "s").f64_prop("wf_increment", 0.5);
    m.str("/'G'/'v'").std_index(2, 4).u32(4);
    m.str("NI_Number_Of_Scales").u32(7).u32(1);
    m.str_prop("NI_Scale[0]_Scale_Type", "Linear");
    m.f64_prop("NI_Scale[0]_Linear_Slope", 0.25)
        .f64_prop("NI_Scale[0]_Linear_Y_Intercept", 1.0);
    let mut d = W::new(big);
    for i in 0..4 {
        d.u64(f64::to_bits(i as f64 * 0.5));
    }
    for i in 0..4u16 {
        let b = if big {
            (i * 100).to_be_bytes()
        } else {
            (i * 100).to_le_bytes()
        };
        d.out.extend_from_slice(&b);
    }
    let mut file = segment(META | NEW_LIST | RAW, big, &m.out, &d.out);

    let mut m2 = W::new(big);
    m2.u32(2);
    m2.str("/'G'/'v'").u32(0).u32(0);
    m2.str("/'G'/'n'").std_index(5, 4).u32(0);
    let mut d2 = d.out.clone();
    d2.extend_from_slice(&[1, 2, 3, 4]);
    file.extend(segment(META | RAW, big, &m2.out, &d2));
    file.extend(segment(RAW, big, &[], &d2));
    file
}

/// Interleaved i16 + f32, two chunks.
fn interleaved() -> Vec<u8> {
    let mut m = W::new(false);
    m.u32(2);
    m.str("/'I'/'a'").std_index(2, 3).u32(0);
    m.str("/'I'/'b'").std_index(9, 3).u32(0);
    let mut d = Vec::new();
    for i in 0..6i16 {
        d.extend_from_slice(&i.to_le_bytes());
        d.extend_from_slice(&(f32::from(i) * 1.5).to_le_bytes());
    }
    segment(META | NEW_LIST | RAW | INTERLEAVED, false, &m.out, &d)
}

/// Two DAQmx int16 channels in one 4-byte buffer, scale 0 the scaler, scale 1 linear.
fn daqmx() -> Vec<u8> {
    let mut m = W::new(false);
    m.u32(2);
    for (name, offset) in [("/'D'/'ai0'", 0u32), ("/'D'/'ai1'", 2)] {
        m.str(name).u32(0x1269).u32(0xFFFF_FFFF).u32(1).u64(5);
        m.u32(1).u32(3).u32(0).u32(offset).u32(0).u32(0);
        m.u32(1).u32(4);
        m.u32(5);
        m.str("NI_Number_Of_Scales").u32(7).u32(2);
        m.str_prop("NI_Scale[1]_Scale_Type", "Linear");
        m.f64_prop("NI_Scale[1]_Linear_Slope", 0.001)
            .f64_prop("NI_Scale[1]_Linear_Y_Intercept", -1.0);
        m.str("NI_Scale[1]_Linear_Input_Source").u32(7).u32(0);
    }
    let d: Vec<u8> = (0..10i16)
        .flat_map(|i| (i * 1111 - 5000).to_le_bytes())
        .collect();
    segment(META | NEW_LIST | RAW, false, &m.out, &d)
}

fn valid_files() -> Vec<Vec<u8>> {
    vec![contiguous(false), contiguous(true), interleaved(), daqmx()]
}

/// Where each segment of a valid file ends.
fn boundaries(file: &[u8]) -> Vec<usize> {
    let mut out = Vec::new();
    let mut pos = 0usize;
    while pos + 28 <= file.len() {
        let big = file[pos + 4] & (BIG as u8) != 0;
        let raw: [u8; 8] = file[pos + 12..pos + 20].try_into().expect("8 bytes");
        let next = if big {
            u64::from_be_bytes(raw)
        } else {
            u64::from_le_bytes(raw)
        };
        pos += 28 + next as usize;
        out.push(pos);
    }
    out
}

/// Opens and reads everything; panics only if the contract is broken.
fn exercise(bytes: &[u8]) {
    let _ = tdms::looks_like_tdms(bytes);
    if let Ok(file) = tdms::open(bytes) {
        for (i, info) in file.channels().iter().enumerate() {
            assert!(info.len <= bytes.len(), "len beyond the file size");
            if let Ok(values) = file.read(i) {
                assert_eq!(
                    values.len(),
                    info.len,
                    "read of {} returned a different length",
                    info.name
                );
            }
            if let Some(Ok(t)) = file.times(i) {
                assert_eq!(t.len(), info.len);
            }
        }
    }
}

#[test]
fn builders_read_back() {
    let file = contiguous(false);
    let t = tdms::open(&file).expect("contiguous");
    let names: Vec<_> = t
        .channels()
        .iter()
        .map(|c| (c.name.as_str(), c.len))
        .collect();
    assert_eq!(names, [("t", 12), ("v", 12), ("n", 8)]);
    assert_eq!(t.read(1).expect("v")[..4], [1.0, 26.0, 51.0, 76.0]);
    assert_eq!(t.channels()[0].unit, "s");
    let be_file = contiguous(true);
    let be = tdms::open(&be_file).expect("big endian");
    for i in 0..3 {
        assert_eq!(be.read(i).expect("be"), t.read(i).expect("le"));
    }
    let il_file = interleaved();
    let il = tdms::open(&il_file).expect("interleaved");
    assert_eq!(il.read(0).expect("a"), [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
    assert_eq!(il.read(1).expect("b"), [0.0, 1.5, 3.0, 4.5, 6.0, 7.5]);
    let dq_file = daqmx();
    let dq = tdms::open(&dq_file).expect("daqmx");
    let ai1 = dq.read(1).expect("ai1");
    assert_eq!(ai1.len(), 5);
    assert_eq!(ai1[0].to_bits(), (-3889.0f64 * 0.001 - 1.0).to_bits());
    for f in valid_files() {
        exercise(&f);
    }
}

/// A single-object segment whose fields can each be made to lie.
fn lying(count: u32, path_len: u32, values: u64, props: u32, raw_offset: Option<u64>) -> Vec<u8> {
    let mut m = W::new(false);
    m.u32(count);
    m.u32(path_len);
    m.out.extend_from_slice(b"/'G'/'x'");
    m.std_index(10, values).u32(props);
    let data = [0u8; 16];
    let mut seg = segment(META | NEW_LIST | RAW, false, &m.out, &data);
    if let Some(off) = raw_offset {
        seg[20..28].copy_from_slice(&off.to_le_bytes());
    }
    seg
}

#[test]
fn lying_lengths_are_refused() {
    for (name, file) in [
        ("object count", lying(u32::MAX, 8, 2, 0, None)),
        ("path longer than file", lying(1, u32::MAX, 2, 0, None)),
        ("value count", lying(1, 8, u64::MAX, 0, None)),
        (
            "value count x width overflows",
            lying(1, 8, u64::MAX / 4, 0, None),
        ),
        ("property count", lying(1, 8, 2, u32::MAX, None)),
        ("raw data offset", lying(1, 8, 2, 0, Some(u64::MAX - 10))),
    ] {
        assert!(tdms::open(&file).is_err(), "{name} accepted");
    }
    // A next-segment offset that overflows the position.
    let mut f = contiguous(false);
    f[12..20].copy_from_slice(&(u64::MAX - 5).to_le_bytes());
    assert!(tdms::open(&f).is_err());
    // More values than bytes (counts that lie about the data) must not reach `read`.
    exercise(&lying(1, 8, 1 << 40, 0, None));
}

#[test]
fn truncated_last_segment_names_it() {
    let file = contiguous(false);
    let cut = &file[..file.len() - 3];
    let err = tdms::open(cut).expect_err("cut file");
    // Segment 2 starts after the first two.
    let first = 28 + u64::from_le_bytes(file[12..20].try_into().expect("8 bytes"));
    let second = first
        + 28
        + u64::from_le_bytes(
            file[first as usize + 12..first as usize + 20]
                .try_into()
                .expect("8"),
        );
    assert_eq!(err.place, format!("segment 2 at byte {second}"));
    assert!(
        err.message
            .contains("the DAQ was stopped before it closed the file"),
        "{err}"
    );
    // Cut inside the lead-in too.
    let err = tdms::open(&file[..second as usize + 10]).expect_err("cut lead-in");
    assert_eq!(err.place, format!("segment 2 at byte {second}"));
}

#[test]
fn cyclic_and_exploding_scale_chains_err() {
    // Scale 0 linear on itself.
    let mut m = W::new(false);
    m.u32(1);
    m.str("/'G'/'x'").std_index(10, 2).u32(4);
    m.str("NI_Number_Of_Scales").u32(7).u32(1);
    m.str_prop("NI_Scale[0]_Scale_Type", "Linear");
    m.f64_prop("NI_Scale[0]_Linear_Slope", 1.0)
        .f64_prop("NI_Scale[0]_Linear_Y_Intercept", 0.0);
    let mut m_cycle = m.out.clone();
    m_cycle.extend_from_slice(&[0; 0]);
    let mut w = W {
        big: false,
        out: m_cycle,
    };
    // Patch the property count to 5 and add the input source 0 (itself).
    let pos = 4 + 4 + 8 + 20;
    w.out[pos..pos + 4].copy_from_slice(&5u32.to_le_bytes());
    w.str("NI_Scale[0]_Linear_Input_Source").u32(7).u32(0);
    let file = segment(META | NEW_LIST | RAW, false, &w.out, &[0; 16]);
    let t = tdms::open(&file).expect("opens");
    assert!(t.read(0).is_err());

    // 200 Add scales each taking the previous one twice: 2^200 evaluations unless bounded.
    let mut m = W::new(false);
    m.u32(1);
    let n = 200u32;
    m.str("/'G'/'x'").std_index(10, 2).u32(1 + 3 * n);
    m.str("NI_Number_Of_Scales").u32(7).u32(n);
    for i in 0..n {
        let src = if i == 0 { 0xFFFF_FFFF } else { i - 1 };
        m.str_prop(&format!("NI_Scale[{i}]_Scale_Type"), "Add");
        m.str(&format!("NI_Scale[{i}]_Add_Left_Operand_Input_Source"))
            .u32(7)
            .u32(src);
        m.str(&format!("NI_Scale[{i}]_Add_Right_Operand_Input_Source"))
            .u32(7)
            .u32(src);
    }
    let file = segment(META | NEW_LIST | RAW, false, &m.out, &[0; 16]);
    let t = tdms::open(&file).expect("opens");
    assert!(t.read(0).is_err());
}

#[test]
fn carried_object_lists_are_bounded() {
    // 50 000 objects, then 200 000 tiny metadata segments each changing one object: the
    // carried lists would be 10^10 entries; the entry budget refuses instead of hanging.
    let mut m = W::new(false);
    let n = 50_000u32;
    m.u32(n);
    for i in 0..n {
        m.str(&format!("/'G'/'c{i}'")).u32(0xFFFF_FFFF).u32(0);
    }
    let mut file = segment(META | NEW_LIST, false, &m.out, &[]);
    let mut m2 = W::new(false);
    m2.u32(1);
    m2.str("/'G'/'c0'").u32(0xFFFF_FFFF).u32(0);
    let small = segment(META, false, &m2.out, &[]);
    for _ in 0..200_000 {
        file.extend_from_slice(&small);
    }
    let start = std::time::Instant::now();
    let err = tdms::open(&file).expect_err("refused by the entry budget");
    assert!(err.message.contains("far more entries"), "{err}");
    assert!(start.elapsed().as_secs() < 20, "took {:?}", start.elapsed());
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 2000,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn random_bytes(tagged in any::<bool>(), body in proptest::collection::vec(any::<u8>(), 0..600)) {
        let mut bytes = if tagged { b"TDSm".to_vec() } else { Vec::new() };
        bytes.extend(body);
        exercise(&bytes);
    }

    #[test]
    fn truncations(which in 0usize..4, cut in any::<prop::sample::Index>()) {
        let file = &valid_files()[which];
        let n = cut.index(file.len() + 1);
        exercise(&file[..n]);
        if n > 0 && !boundaries(file).contains(&n) {
            // A file cut anywhere but between segments is refused, never read short.
            prop_assert!(tdms::open(&file[..n]).is_err());
        }
    }

    #[test]
    fn byte_flips(which in 0usize..4,
                  flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..6)) {
        let mut file = valid_files()[which].clone();
        for (at, value) in flips {
            let i = at.index(file.len());
            file[i] = value;
        }
        exercise(&file);
    }

    #[test]
    fn word_flips(which in 0usize..4, at in any::<prop::sample::Index>(),
                  value in prop_oneof![Just(u32::MAX), Just(0u32), Just(0x1269), Just(0x8000_0000), any::<u32>()]) {
        // Whole 32-bit fields set to extreme values: counts, lengths, headers.
        let mut file = valid_files()[which].clone();
        let i = at.index(file.len().saturating_sub(4));
        file[i..i + 4].copy_from_slice(&value.to_le_bytes());
        exercise(&file);
    }
}
