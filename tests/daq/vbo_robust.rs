//! The VBO reader on hostile text: nothing panics, and every listed channel reads back with its
//! listed length or not at all.

use proptest::prelude::*;
use rrlab::trace::recording::Recording;
use rrlab::trace::vbo;

const FILE: &str = "File created on 14/12/2026 at 09:55:20\r\n[header]\r\nsatellites\r\ntime\r\nvelocity kmh\r\n[channel units]\r\n-\r\nHHMMSS.SS\r\nkm/h\r\n[column names]\r\nsats time velocity\r\n[data]\r\n009 095520.20 081.512\r\n009 095520.30 081.500\r\n009 095520.40 081.488\r\n";

fn exercise(bytes: &[u8]) {
    let _ = vbo::looks_like_vbo(bytes);
    let Ok(file) = vbo::open(bytes) else { return };
    for (i, info) in file.channels().iter().enumerate() {
        if let Ok(values) = file.read(i) {
            assert_eq!(values.len(), info.len, "channel {}", info.name);
        }
        if let Some(Ok(times)) = file.times(i) {
            assert_eq!(times.len(), info.len, "times of {}", info.name);
        }
    }
}

#[test]
fn the_sample_file_reads() {
    let file = vbo::open(FILE.as_bytes()).expect("reads");
    assert_eq!(
        file.channels()[2].unit,
        "km/h",
        "[channel units] wins over the header"
    );
    assert_eq!(file.read(2).ok(), Some(vec![81.512, 81.5, 81.488]));
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        exercise(&bytes);
    }

    #[test]
    fn truncations_and_flips_never_panic(cut in 0..FILE.len(), at in 0..FILE.len(), byte in any::<u8>()) {
        exercise(&FILE.as_bytes()[..cut]);
        let mut flipped = FILE.as_bytes().to_vec();
        flipped[at] = byte;
        exercise(&flipped);
    }
}
