//! Hostile-input properties of the MDF 4 reader: nothing panics, loops or over-allocates,
//! and every channel either errs or yields exactly `len` values.
#![expect(
    clippy::float_cmp,
    reason = "the writer stores exact binary values; reading them back must give the same bits"
)]

use crate::mdf4_writer::{Chan, Dg, Group, Storage, build, sample_files};
use proptest::prelude::*;
use rrlab::trace::mdf4;
use rrlab::trace::recording::{Recording, TimeBase};

/// Opens `bytes` and reads every channel; a read must err or give `len` values.
fn exercise(bytes: &[u8]) {
    let Ok(rec) = mdf4::open(bytes) else {
        return;
    };
    for (i, info) in rec.channels().iter().enumerate() {
        if let Ok(v) = rec.read(i) {
            assert_eq!(v.len(), info.len, "channel {i} '{}'", info.name);
        }
        if let Some(Ok(t)) = rec.times(i) {
            assert_eq!(t.len(), info.len, "times of channel {i} '{}'", info.name);
        }
    }
}

#[test]
fn sample_files_read_back() {
    for (k, bytes) in sample_files().iter().enumerate() {
        let rec = mdf4::open(bytes).expect("opens");
        let names: Vec<&str> = rec.channels().iter().map(|c| c.name.as_str()).collect();
        assert_eq!(&names[..5], &["t", "x", "count", "bits", "rat"], "file {k}");
        let t = rec.read(0).expect("t");
        assert_eq!(t.len(), 40);
        assert_eq!(t[7], 7.0 * 0.01);
        assert_eq!(rec.read(1).expect("x")[5], 7.5);
        assert_eq!(rec.read(2).expect("count")[4], 12.0 * 0.5 - 1.0);
        // Byte 14 of record 6 is 0x86; bits 1..4 of it are 0b011.
        assert_eq!(rec.read(3).expect("bits")[6], 3.0);
        assert_eq!(
            rec.read(4).expect("rat")[2],
            (2.0 * 6.0 + 1.0) / (0.5 * 6.0 + 4.0)
        );
        assert_eq!(rec.channels()[1].time, TimeBase::Master(0));
        assert_eq!(rec.channels()[0].time, TimeBase::IsMaster);
        if names.len() > 5 {
            // The unsorted DG: groups CG1, CG2, each on its own master.
            assert_eq!(rec.channels()[5].group, "CG1");
            assert_eq!(rec.channels()[7].group, "CG2");
            assert_eq!(rec.channels()[6].time, TimeBase::Master(5));
            assert_eq!(rec.channels()[8].time, TimeBase::Master(7));
            let a = rec.read(6).expect("a");
            assert_eq!(a.len(), 30);
            assert_eq!(a[29], 24.0);
            let b = rec.read(8).expect("b");
            assert_eq!(b, (0..10).map(|i| -(3.0 * i as f64)).collect::<Vec<_>>());
            assert_eq!(rec.read(7).expect("t2")[3], 9.0);
        }
    }
}

fn one_group(cycles: u64, stream: Vec<u8>, storage: Storage) -> Vec<u8> {
    build(&[Dg {
        rec_id_size: 0,
        groups: vec![Group {
            name: None,
            record_id: 0,
            data_bytes: 8,
            cycles,
            channels: vec![Chan::master("t", 0)],
        }],
        stream,
        storage,
    }])
}

#[test]
fn lying_cycle_count_is_refused_before_allocating() {
    let bytes = one_group(u64::MAX / 2, vec![0; 80], Storage::Dt);
    let rec = mdf4::open(&bytes).expect("index still opens");
    let err = rec.read(0).expect_err("must refuse");
    assert!(
        err.message.contains("data blocks hold only 80 bytes"),
        "{err}"
    );
    assert!(err.place.starts_with("block DG at byte 0x"), "{err}");
}

#[test]
fn deflate_bomb_is_capped() {
    // 64 MiB of zeros compress to ~64 KiB; declare 1 KiB so the inflate limit trips.
    let mut bytes = one_group(128, vec![0; 64 << 20], Storage::Dz { transpose: false });
    let at = find(&bytes, b"##DZ") + 24 + 8;
    bytes[at..at + 8].copy_from_slice(&1024u64.to_le_bytes());
    let rec = mdf4::open(&bytes).expect("opens");
    let err = rec.read(0).expect_err("bomb refused");
    assert!(err.place.starts_with("block DZ"), "{err}");
    // A declared size beyond what deflate can produce is refused from the header alone.
    bytes[at..at + 8].copy_from_slice(&(1u64 << 40).to_le_bytes());
    let rec = mdf4::open(&bytes).expect("opens");
    assert!(
        rec.read(0)
            .expect_err("lie")
            .message
            .contains("more than deflate")
    );
}

#[test]
fn cyclic_channel_chain_is_refused() {
    let mut bytes = one_group(10, vec![0; 80], Storage::Dt);
    let cn = find(&bytes, b"##CN");
    // cn_cn_next pointing back at itself.
    bytes[cn + 24..cn + 32].copy_from_slice(&(cn as u64).to_le_bytes());
    let err = mdf4::open(&bytes).expect_err("cycle");
    assert!(err.message.contains("reached twice"), "{err}");
}

#[test]
fn out_of_range_link_is_refused() {
    let mut bytes = one_group(10, vec![0; 80], Storage::Dt);
    bytes[64 + 24..64 + 32].copy_from_slice(&u64::MAX.to_le_bytes());
    let err = mdf4::open(&bytes).expect_err("bad link");
    assert!(err.message.contains("outside the file"), "{err}");
}

#[test]
fn not_mdf4_is_refused() {
    assert!(!mdf4::looks_like_mdf4(b"MDF     3.30    "));
    assert!(mdf4::open(b"hello").is_err());
    let mut bytes = sample_files().remove(0);
    assert!(mdf4::looks_like_mdf4(&bytes));
    bytes[..8].copy_from_slice(b"UnFinMF ");
    assert!(
        mdf4::open(&bytes)
            .expect_err("unfinalized")
            .message
            .contains("finalize")
    );
}

fn find(hay: &[u8], needle: &[u8]) -> usize {
    hay.windows(needle.len())
        .position(|w| w == needle)
        .expect("block present")
}

proptest! {
    // 512 cases by default; PROPTEST_CASES=N for a longer soak.
    #![proptest_config(ProptestConfig::with_cases(
        std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(512)
    ))]

    #[test]
    fn random_bytes_never_panic(mut bytes in proptest::collection::vec(any::<u8>(), 0..4096)) {
        // Half the cases get a valid identification so the block walk is reached.
        if bytes.len() > 64 && bytes[0] % 2 == 0 {
            bytes[..8].copy_from_slice(b"MDF     ");
            bytes[28..30].copy_from_slice(&410u16.to_le_bytes());
        }
        exercise(&bytes);
    }

    #[test]
    fn truncations_never_panic(file in 0usize..4, cut in any::<prop::sample::Index>()) {
        let bytes = &sample_files()[file];
        exercise(&bytes[..cut.index(bytes.len() + 1)]);
    }

    #[test]
    fn byte_flips_never_panic(
        file in 0usize..4,
        flips in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
    ) {
        let mut bytes = sample_files()[file].clone();
        let n = bytes.len();
        for (at, v) in flips {
            bytes[at.index(n)] = v;
        }
        exercise(&bytes);
    }

    #[test]
    fn header_field_flips_never_panic(
        file in 0usize..4,
        block in any::<prop::sample::Index>(),
        field in 0usize..96,
        v in prop_oneof![Just(0u64), Just(1), Just(u64::MAX), any::<u64>(), 0u64..4096],
    ) {
        // Overwrite a whole u64 near a block start: lengths, links, counts, offsets.
        let mut bytes = sample_files()[file].clone();
        let starts: Vec<usize> = (0..bytes.len().saturating_sub(4))
            .filter(|i| bytes[*i] == b'#' && bytes[i + 1] == b'#')
            .collect();
        let at = starts[block.index(starts.len())] + 8 + field;
        if at + 8 <= bytes.len() {
            bytes[at..at + 8].copy_from_slice(&v.to_le_bytes());
        }
        exercise(&bytes);
    }
}

#[test]
fn transposed_dz_with_a_partial_row_and_hl_list() {
    // 10 records of 8 bytes plus 3 trailing bytes: the tail is stored untransposed.
    let mut stream: Vec<u8> = (0..10u64).flat_map(|i| (i as f64).to_le_bytes()).collect();
    stream.extend_from_slice(&[1, 2, 3]);
    let bytes = one_group(10, stream.clone(), Storage::Dz { transpose: true });
    let rec = mdf4::open(&bytes).expect("opens");
    assert_eq!(
        rec.read(0).expect("t"),
        (0..10).map(f64::from).collect::<Vec<_>>()
    );

    // The same data as a DL behind an HL block.
    let mut bytes = one_group(10, stream, Storage::Dl(13));
    let dl = find(&bytes, b"##DL") as u64;
    while !bytes.len().is_multiple_of(8) {
        bytes.push(0);
    }
    let hl = bytes.len() as u64;
    bytes.extend_from_slice(b"##HL\0\0\0\0");
    bytes.extend_from_slice(&40u64.to_le_bytes());
    bytes.extend_from_slice(&1u64.to_le_bytes());
    bytes.extend_from_slice(&dl.to_le_bytes());
    bytes.extend_from_slice(&[0; 8]);
    let dg = find(&bytes, b"##DG");
    bytes[dg + 24 + 16..dg + 24 + 24].copy_from_slice(&hl.to_le_bytes());
    let rec = mdf4::open(&bytes).expect("opens");
    assert_eq!(rec.read(0).expect("t")[9], 9.0);
}

#[test]
fn virtual_master_is_the_record_index_converted() {
    let mut t = Chan::master("t", 0);
    t.cn_type = 3;
    t.bits = 0;
    t.conv = Some((1, vec![0.5, 0.01]));
    let bytes = build(&[Dg {
        rec_id_size: 0,
        groups: vec![Group {
            name: None,
            record_id: 0,
            data_bytes: 2,
            cycles: 4,
            channels: vec![t, Chan::new("v", 2, 0, 16)],
        }],
        stream: [1i16, -2, 3, -4]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect(),
        storage: Storage::Dt,
    }]);
    let rec = mdf4::open(&bytes).expect("opens");
    assert_eq!(rec.channels()[1].time, TimeBase::Master(0));
    assert_eq!(
        rec.times(1).expect("time").expect("ok"),
        vec![0.5, 0.51, 0.52, 0.53]
    );
    assert_eq!(rec.read(1).expect("v"), vec![1.0, -2.0, 3.0, -4.0]);
}

#[test]
fn refusals_name_the_channel() {
    let mut s = Chan::new("label", 6, 0, 16);
    s.unit = "-";
    let mut alg = Chan::new("alg", 0, 0, 16);
    alg.conv = Some((3, vec![]));
    let bytes = build(&[Dg {
        rec_id_size: 0,
        groups: vec![Group {
            name: None,
            record_id: 0,
            data_bytes: 2,
            cycles: 1,
            channels: vec![s, alg],
        }],
        stream: vec![0, 0],
        storage: Storage::Dt,
    }]);
    let rec = mdf4::open(&bytes).expect("opens");
    let e = rec.read(0).expect_err("string");
    assert!(
        e.message.contains("'label'") && e.message.contains("string"),
        "{e}"
    );
    assert!(e.place.starts_with("block CN at byte 0x"), "{e}");
    let e = rec.read(1).expect_err("algebraic");
    assert!(
        e.message.contains("'alg'") && e.message.contains("algebraic"),
        "{e}"
    );
    assert!(e.place.starts_with("block CC at byte 0x"), "{e}");
}
