//! A minimal MDF 4.10 writer for tests and the throughput bench: builds files block by block
//! from the spec, so that the property tests and the bench need no Python.

#![allow(
    dead_code,
    reason = "each test binary uses a different part of the writer"
)]

/// One channel (CN block) to write.
pub struct Chan {
    pub name: &'static str,
    pub unit: &'static str,
    /// cn_type: 0 data, 2 master, 3 virtual master.
    pub cn_type: u8,
    /// cn_sync_type: 1 time.
    pub sync: u8,
    /// cn_data_type: 0 uint LE, 2 int LE, 4 float LE, …
    pub dtype: u8,
    pub bit_off: u8,
    pub byte_off: u32,
    pub bits: u32,
    /// CC block: type and parameters.
    pub conv: Option<(u8, Vec<f64>)>,
}

impl Chan {
    pub fn new(name: &'static str, dtype: u8, byte_off: u32, bits: u32) -> Self {
        Self {
            name,
            unit: "",
            cn_type: 0,
            sync: 0,
            dtype,
            bit_off: 0,
            byte_off,
            bits,
            conv: None,
        }
    }
    pub fn master(name: &'static str, byte_off: u32) -> Self {
        Self {
            cn_type: 2,
            sync: 1,
            unit: "s",
            ..Self::new(name, 4, byte_off, 64)
        }
    }
}

/// One channel group (CG block).
pub struct Group {
    pub name: Option<&'static str>,
    pub record_id: u64,
    pub data_bytes: u32,
    pub cycles: u64,
    pub channels: Vec<Chan>,
}

/// How a data group's record stream is stored.
#[derive(Clone, Copy)]
pub enum Storage {
    Dt,
    /// A DL list of DT blocks of about this many bytes (cut anywhere, even inside records).
    Dl(usize),
    /// One DZ block; transposed with the record size as column count when set.
    Dz {
        transpose: bool,
    },
    /// A DL list of transposed DZ blocks of whole records, about this many bytes each.
    DlDz(usize),
}

/// One data group (DG block) and its data.
pub struct Dg {
    pub rec_id_size: u8,
    pub groups: Vec<Group>,
    pub stream: Vec<u8>,
    pub storage: Storage,
}

#[derive(Default)]
struct W {
    buf: Vec<u8>,
}

impl W {
    fn block(&mut self, id: &[u8; 2], links: &[u64], data: &[u8]) -> u64 {
        while !self.buf.len().is_multiple_of(8) {
            self.buf.push(0);
        }
        let addr = self.buf.len() as u64;
        self.buf.extend_from_slice(b"##");
        self.buf.extend_from_slice(id);
        self.buf.extend_from_slice(&[0; 4]);
        let len = 24 + 8 * links.len() + data.len();
        self.buf.extend_from_slice(&(len as u64).to_le_bytes());
        self.buf
            .extend_from_slice(&(links.len() as u64).to_le_bytes());
        for l in links {
            self.buf.extend_from_slice(&l.to_le_bytes());
        }
        self.buf.extend_from_slice(data);
        addr
    }
    fn set_link(&mut self, block: u64, i: usize, target: u64) {
        let at = block as usize + 24 + 8 * i;
        self.buf[at..at + 8].copy_from_slice(&target.to_le_bytes());
    }
    fn tx(&mut self, s: &str) -> u64 {
        if s.is_empty() {
            return 0;
        }
        let mut d = s.as_bytes().to_vec();
        d.push(0);
        self.block(b"TX", &[], &d)
    }
}

/// Bytes of a finalized MDF 4.10 file holding `dgs`.
pub fn build(dgs: &[Dg]) -> Vec<u8> {
    let mut w = W::default();
    w.buf.extend_from_slice(b"MDF     4.10    rrlabtst");
    w.buf.extend_from_slice(&[0; 4]);
    w.buf.extend_from_slice(&410u16.to_le_bytes());
    w.buf.resize(64, 0);
    let mut hd_data = vec![0u8; 32];
    hd_data[8..12].copy_from_slice(&[0; 4]);
    let hd = w.block(b"HD", &[0; 6], &hd_data);
    let mut prev_dg: Option<u64> = None;
    for dg in dgs {
        let mut prev_cg: Option<u64> = None;
        let mut first_cg = 0;
        for g in &dg.groups {
            let mut prev_cn: Option<u64> = None;
            let mut first_cn = 0;
            for c in &g.channels {
                let cc = match &c.conv {
                    None => 0,
                    Some((t, vals)) => {
                        let mut d = vec![*t, 0, 0, 0, 0, 0];
                        d.extend_from_slice(&(vals.len() as u16).to_le_bytes());
                        d.extend_from_slice(&[0; 16]);
                        for v in vals {
                            d.extend_from_slice(&v.to_le_bytes());
                        }
                        w.block(b"CC", &[0; 4], &d)
                    }
                };
                let name = w.tx(c.name);
                let unit = w.tx(c.unit);
                let mut d = vec![c.cn_type, c.sync, c.dtype, c.bit_off];
                d.extend_from_slice(&c.byte_off.to_le_bytes());
                d.extend_from_slice(&c.bits.to_le_bytes());
                d.resize(72, 0);
                let cn = w.block(b"CN", &[0, 0, name, 0, cc, 0, unit, 0], &d);
                match prev_cn {
                    Some(p) => w.set_link(p, 0, cn),
                    None => first_cn = cn,
                }
                prev_cn = Some(cn);
            }
            let acq = g.name.map_or(0, |n| w.tx(n));
            let mut d = Vec::new();
            d.extend_from_slice(&g.record_id.to_le_bytes());
            d.extend_from_slice(&g.cycles.to_le_bytes());
            d.extend_from_slice(&[0; 8]);
            d.extend_from_slice(&g.data_bytes.to_le_bytes());
            d.extend_from_slice(&0u32.to_le_bytes());
            let cg = w.block(b"CG", &[0, first_cn, acq, 0, 0, 0], &d);
            match prev_cg {
                Some(p) => w.set_link(p, 0, cg),
                None => first_cg = cg,
            }
            prev_cg = Some(cg);
        }
        let data = match dg.storage {
            Storage::Dt => w.block(b"DT", &[], &dg.stream),
            Storage::Dl(piece) => {
                let addrs: Vec<u64> = dg
                    .stream
                    .chunks(piece.max(1))
                    .map(|c| w.block(b"DT", &[], c))
                    .collect();
                let mut links = vec![0];
                links.extend_from_slice(&addrs);
                let mut d = vec![0u8; 4];
                d.extend_from_slice(&(addrs.len() as u32).to_le_bytes());
                let mut off = 0u64;
                for c in dg.stream.chunks(piece.max(1)) {
                    d.extend_from_slice(&off.to_le_bytes());
                    off += c.len() as u64;
                }
                w.block(b"DL", &links, &d)
            }
            Storage::Dz { transpose } => w.dz(&dg.stream, record_len(dg), transpose),
            Storage::DlDz(piece) => {
                let cols = record_len(dg);
                let piece = (piece / cols).max(1) * cols;
                let addrs: Vec<u64> = dg
                    .stream
                    .chunks(piece)
                    .map(|c| w.dz(c, cols, true))
                    .collect();
                let mut links = vec![0];
                links.extend_from_slice(&addrs);
                let mut d = vec![1u8, 0, 0, 0];
                d.extend_from_slice(&(addrs.len() as u32).to_le_bytes());
                d.extend_from_slice(&(piece as u64).to_le_bytes());
                w.block(b"DL", &links, &d)
            }
        };
        let mut d = vec![dg.rec_id_size];
        d.resize(8, 0);
        let dgb = w.block(b"DG", &[0, first_cg, data, 0], &d);
        match prev_dg {
            Some(p) => w.set_link(p, 0, dgb),
            None => w.set_link(hd, 0, dgb),
        }
        prev_dg = Some(dgb);
    }
    w.buf
}

fn record_len(dg: &Dg) -> usize {
    dg.rec_id_size as usize + dg.groups.first().map_or(1, |g| g.data_bytes as usize)
}

impl W {
    /// A DZ block of `org` (transposed with `cols` columns when asked).
    fn dz(&mut self, org: &[u8], cols: usize, transpose: bool) -> u64 {
        let packed = if transpose {
            transposed(org, cols)
        } else {
            org.to_vec()
        };
        let z = miniz_oxide::deflate::compress_to_vec_zlib(&packed, 1);
        let mut d = b"DT".to_vec();
        d.push(u8::from(transpose));
        d.push(0);
        d.extend_from_slice(&(cols as u32).to_le_bytes());
        d.extend_from_slice(&(org.len() as u64).to_le_bytes());
        d.extend_from_slice(&(z.len() as u64).to_le_bytes());
        d.extend_from_slice(&z);
        self.block(b"DZ", &[], &d)
    }
}

/// The MDF transposition: whole rows of `cols` bytes stored column by column, tail as is.
fn transposed(data: &[u8], cols: usize) -> Vec<u8> {
    let rows = data.len() / cols;
    let mut out = Vec::with_capacity(data.len());
    for c in 0..cols {
        for r in 0..rows {
            out.push(data[r * cols + c]);
        }
    }
    out.extend_from_slice(&data[rows * cols..]);
    out
}

/// A small file with a sorted two-group DG pair and an unsorted DG, each storage kind.
pub fn sample_files() -> Vec<Vec<u8>> {
    let sorted = |storage: Storage| {
        let n = 40u64;
        let mut stream = Vec::new();
        for i in 0..n {
            stream.extend_from_slice(&(i as f64 * 0.01).to_le_bytes());
            stream.extend_from_slice(&(i as f32 * 1.5).to_le_bytes());
            stream.extend_from_slice(&((i * 3) as u16).to_le_bytes());
            stream.push((i % 7) as u8 | 0x80);
        }
        let mut count = Chan::new("count", 0, 12, 16);
        count.conv = Some((1, vec![-1.0, 0.5]));
        let mut bits = Chan::new("bits", 0, 14, 3);
        bits.bit_off = 1;
        let mut rat = Chan::new("rat", 0, 12, 16);
        rat.conv = Some((2, vec![0.0, 2.0, 1.0, 0.0, 0.5, 4.0]));
        Dg {
            rec_id_size: 0,
            groups: vec![Group {
                name: Some("g"),
                record_id: 0,
                data_bytes: 15,
                cycles: n,
                channels: vec![
                    Chan::master("t", 0),
                    Chan::new("x", 4, 8, 32),
                    count,
                    bits,
                    rat,
                ],
            }],
            stream,
            storage,
        }
    };
    let unsorted = || {
        let mut stream = Vec::new();
        for i in 0..30u64 {
            stream.push(1);
            stream.extend_from_slice(&(i as f64).to_le_bytes());
            stream.extend_from_slice(&(i as i16 - 5).to_le_bytes());
            if i % 3 == 0 {
                stream.push(2);
                stream.extend_from_slice(&(i as f64).to_le_bytes());
                stream.extend_from_slice(&(-(i as f64)).to_le_bytes());
            }
        }
        Dg {
            rec_id_size: 1,
            groups: vec![
                Group {
                    name: None,
                    record_id: 1,
                    data_bytes: 10,
                    cycles: 30,
                    channels: vec![Chan::master("t", 0), Chan::new("a", 2, 8, 16)],
                },
                Group {
                    name: None,
                    record_id: 2,
                    data_bytes: 16,
                    cycles: 10,
                    channels: vec![Chan::master("t", 0), Chan::new("b", 4, 8, 64)],
                },
            ],
            stream,
            storage: Storage::Dl(37),
        }
    };
    vec![
        build(&[sorted(Storage::Dt), unsorted()]),
        build(&[sorted(Storage::Dl(50))]),
        build(&[sorted(Storage::Dz { transpose: false })]),
        build(&[sorted(Storage::Dz { transpose: true }), unsorted()]),
    ]
}
