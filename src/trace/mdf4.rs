//! A narrow, bounds-checked reader for ASAM MDF 4.0–4.2 files held in memory.
//!
//! [`open`] walks the block graph (ID, HD, DG, CG, CN, CC, TX/MD and the headers of the data
//! block chains) and builds the channel index; it decodes no samples and copies nothing of the
//! file. [`Recording::read`] then decodes one channel by streaming over its data group's
//! records, inflating one `##DZ` block at a time.
//!
//! The input is an untrusted upload, so every address, length and count in the file is checked
//! before it is used: blocks must lie inside the file, link chains are walked with a visited
//! set, `cycle count × record size` must fit in the data the chain really holds, and a data
//! group's declared (inflated) size is capped at [`data_limit`] of the file size. Anything
//! malformed becomes a [`FormatError`] naming the block and its byte address.
//!
//! Read: little-endian and big-endian integers (1–64 bits, any bit offset for little-endian),
//! `f32`/`f64`; sorted and unsorted data groups (record ids of 1/2/4/8 bytes, VLSD channel
//! groups skipped over); `##DT`, `##DL` chains, `##DZ` (deflate and transposed deflate) and
//! `##HL`; conversions identity, linear, rational and value-to-value tables (with and without
//! interpolation); virtual master/data channels. Listed but refused on read: strings, byte
//! arrays, VLSD and maximum-length channels, arrays (`##CA`), half floats, `##DV`/`##DI`
//! column storage, algebraic, range and text conversions.

use std::collections::HashSet;

use super::recording::{ChannelInfo, FormatError, Recording, TimeBase};

/// Size of the identification block at the start of every MDF file.
const ID_BLOCK_LEN: usize = 64;
/// Address of the header block, right after the identification block.
const HD_ADDR: u64 = 64;
/// A common block header: `##XX`, 4 reserved bytes, u64 length, u64 link count.
const HEADER_LEN: usize = 24;
/// Deflate cannot expand input by more than about 1032:1; a DZ block claiming more lies.
const MAX_DEFLATE_RATIO: u64 = 1032;
/// More channels than this in one upload is a crafted file, not a logger's.
const MAX_CHANNELS: usize = 1 << 20;

/// The most bytes (plain plus declared inflated) one data group's chain may hold for a file of
/// `file_len` bytes: 32× the file, at least 64 MiB (small files compress well), at most 4 GiB.
///
/// This bounds what one [`Recording::read`] allocates and inflates, whatever the file claims.
/// 32× rather than 8×: transposed deflate of slowly varying logger channels reaches 10–15×
/// (the throughput example's synthetic traces compress 12×), and such files must still open.
pub fn data_limit(file_len: usize) -> u64 {
    (file_len as u64)
        .saturating_mul(32)
        .clamp(64 << 20, 4 << 30)
}

/// Whether `bytes` start with an MDF 4.x identification block (`MDF     `, version 4xx).
///
/// Unfinalized files (`UnFinMF `) are not recognised: their counts cannot be trusted.
pub fn looks_like_mdf4(bytes: &[u8]) -> bool {
    bytes.len() >= ID_BLOCK_LEN
        && bytes.starts_with(b"MDF     ")
        && (400..500).contains(&le_u16(bytes, 28))
}

/// Indexes an MDF 4.x file from its bytes: parses the block graph, decodes no samples.
///
/// Structural problems (a broken identification, header, DG, CG or CN chain) fail here;
/// problems confined to one channel (an unsupported data type or conversion) or one data group
/// (a broken data block chain) are reported when that channel is read.
pub fn open(bytes: &[u8]) -> Result<Mdf4<'_>, FormatError> {
    Parser::new(bytes).parse()
}

/// An indexed MDF 4.x file borrowing the upload's bytes.
pub struct Mdf4<'a> {
    buf: &'a [u8],
    channels: Vec<ChannelInfo>,
    specs: Vec<ChannelSpec>,
    groups: Vec<DataGroup>,
}

impl std::fmt::Debug for Mdf4<'_> {
    // Not derived: that would print the whole file.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mdf4")
            .field("bytes", &self.buf.len())
            .field("channels", &self.channels)
            .finish_non_exhaustive()
    }
}

impl Mdf4<'_> {
    /// The MDF version of the file, e.g. 410 for 4.10.
    pub fn version(&self) -> u16 {
        le_u16(self.buf, 28)
    }
}

impl Recording for Mdf4<'_> {
    fn channels(&self) -> &[ChannelInfo] {
        &self.channels
    }

    fn read(&self, index: usize) -> Result<Vec<f64>, FormatError> {
        let (Some(info), Some(spec)) = (self.channels.get(index), self.specs.get(index)) else {
            return Err(FormatError::at(
                "channel index",
                format!(
                    "channel {index} does not exist; the file has {} channels",
                    self.channels.len()
                ),
            ));
        };
        let conv = spec.conv.as_ref().map_err(Clone::clone)?;
        let mut values = match &spec.source {
            Source::Refused(e) => return Err(e.clone()),
            // Virtual channels store nothing: their raw value is the record index.
            Source::Index => (0..info.len).map(|i| i as f64).collect(),
            Source::Stored(field) => {
                let group = self
                    .groups
                    .get(spec.dg)
                    .ok_or_else(|| FormatError::at(spec.place.clone(), "data group missing"))?;
                let frags = group.frags.as_ref().map_err(Clone::clone)?;
                self.decode_field(group, frags, spec, field, info.len)?
            }
        };
        conv.apply(&mut values);
        Ok(values)
    }
}

impl<'a> Mdf4<'a> {
    /// Decodes `want` raw values of `field` from the records of `spec`'s channel group.
    fn decode_field(
        &self,
        group: &DataGroup,
        frags: &[Fragment],
        spec: &ChannelSpec,
        field: &Field,
        want: usize,
    ) -> Result<Vec<f64>, FormatError> {
        // `want` was checked against the bytes the chain holds when the file was opened, so
        // this allocation is bounded by the data limit.
        let mut out = Vec::with_capacity(want);
        let chunks = Chunks {
            buf: self.buf,
            frags,
        };
        macro_rules! run {
            ($decode:expr) => {{
                let decode = $decode;
                let sink = |rec: &[u8]| {
                    out.push(decode(rec));
                    out.len() < want
                };
                if want > 0 {
                    if group.sorted() {
                        walk_sorted(&chunks, group, field.bytes(), sink)?;
                    } else {
                        walk_unsorted(&chunks, group, spec.record_id, sink)?;
                    }
                }
            }};
        }
        let o = field.byte_offset;
        match field.kind {
            FieldKind::F64Le => run!(|r: &[u8]| f64::from_le_bytes(arr8(r, o))),
            FieldKind::F32Le => run!(|r: &[u8]| f64::from(f32::from_le_bytes(arr4(r, o)))),
            FieldKind::F64Be => run!(|r: &[u8]| f64::from_be_bytes(arr8(r, o))),
            FieldKind::F32Be => run!(|r: &[u8]| f64::from(f32::from_be_bytes(arr4(r, o)))),
            FieldKind::U8 => run!(|r: &[u8]| f64::from(r.get(o).copied().unwrap_or(0))),
            FieldKind::I8 => run!(|r: &[u8]| f64::from(r.get(o).copied().unwrap_or(0) as i8)),
            FieldKind::U16Le => run!(|r: &[u8]| f64::from(u16::from_le_bytes(arr2(r, o)))),
            FieldKind::I16Le => run!(|r: &[u8]| f64::from(i16::from_le_bytes(arr2(r, o)))),
            FieldKind::U32Le => run!(|r: &[u8]| f64::from(u32::from_le_bytes(arr4(r, o)))),
            FieldKind::I32Le => run!(|r: &[u8]| f64::from(i32::from_le_bytes(arr4(r, o)))),
            FieldKind::U64Le => run!(|r: &[u8]| u64::from_le_bytes(arr8(r, o)) as f64),
            FieldKind::I64Le => run!(|r: &[u8]| i64::from_le_bytes(arr8(r, o)) as f64),
            FieldKind::Bits {
                bit_offset,
                bit_count,
                nbytes,
                signed,
                big_endian,
            } => run!(|r: &[u8]| {
                let mut tmp = [0u8; 16];
                let src = r.get(o..o + nbytes).unwrap_or(&[]);
                let raw = if big_endian {
                    // Big-endian fields are byte aligned (checked when indexing).
                    tmp[16 - src.len()..].copy_from_slice(src);
                    u128::from_be_bytes(tmp)
                } else {
                    tmp[..src.len()].copy_from_slice(src);
                    u128::from_le_bytes(tmp) >> bit_offset
                };
                let mask = if bit_count >= 64 {
                    u64::MAX
                } else {
                    (1u64 << bit_count) - 1
                };
                let v = (raw as u64) & mask;
                if signed && bit_count < 64 && v >> (bit_count - 1) & 1 == 1 {
                    (v | !mask) as i64 as f64
                } else if signed {
                    v as i64 as f64
                } else {
                    v as f64
                }
            }),
        }
        if out.len() < want {
            return Err(FormatError::at(
                format!("block DG at byte {:#x}", group.addr),
                format!(
                    "channel '{}': its channel group declares {want} records but the data \
                     blocks hold only {}; the file is truncated or was not finalized",
                    spec.name,
                    out.len()
                ),
            ));
        }
        Ok(out)
    }
}

/// `N` bytes of `r` at `o`, zeros if out of range (the field was checked to fit the record,
/// so the zeros never appear; they keep a bad check from ever becoming a panic).
#[inline(always)]
fn arr<const N: usize>(r: &[u8], o: usize) -> [u8; N] {
    r.get(o..o + N)
        .and_then(|s| s.try_into().ok())
        .unwrap_or([0; N])
}
#[inline(always)]
fn arr2(r: &[u8], o: usize) -> [u8; 2] {
    arr::<2>(r, o)
}
#[inline(always)]
fn arr4(r: &[u8], o: usize) -> [u8; 4] {
    arr::<4>(r, o)
}
#[inline(always)]
fn arr8(r: &[u8], o: usize) -> [u8; 8] {
    arr::<8>(r, o)
}

fn le_u16(b: &[u8], o: usize) -> u16 {
    u16::from_le_bytes(arr2(b, o))
}
fn le_u32(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes(arr4(b, o))
}
fn le_u64(b: &[u8], o: usize) -> u64 {
    u64::from_le_bytes(arr8(b, o))
}
fn le_f64(b: &[u8], o: usize) -> f64 {
    f64::from_le_bytes(arr8(b, o))
}

// ---------------------------------------------------------------------------------------------
// Index structures

/// One data group: its record layout and the fragments of its data chain.
#[derive(Debug)]
struct DataGroup {
    addr: u64,
    rec_id_size: usize,
    /// Record layouts of the group's channel groups (VLSD ones included: unsorted data
    /// interleaves their records, which must be skipped).
    layouts: Vec<Layout>,
    /// The data chain, or why it cannot be read.
    frags: Result<Vec<Fragment>, FormatError>,
}

impl DataGroup {
    /// One channel group per data group: records follow each other at a fixed stride.
    fn sorted(&self) -> bool {
        self.layouts.len() == 1
    }
}

#[derive(Debug, Clone, Copy)]
struct Layout {
    record_id: u64,
    /// Bytes after the record id: data bytes + invalidation bytes; `None` for a VLSD channel
    /// group, whose records are a u32 length and that many bytes.
    size: Option<usize>,
    cycles: u64,
}

/// One block of a data chain.
#[derive(Debug, Clone, Copy)]
struct Fragment {
    addr: u64,
    /// Byte range of the block's payload inside the file.
    start: usize,
    len: usize,
    /// For `##DZ`: the inflated length and, for transposed deflate, the column count.
    deflate: Option<(usize, Option<usize>)>,
}

impl Fragment {
    /// Bytes this fragment contributes to the record stream.
    fn out_len(&self) -> u64 {
        self.deflate.map_or(self.len, |(org, _)| org) as u64
    }
}

#[derive(Debug)]
struct ChannelSpec {
    name: String,
    place: String,
    dg: usize,
    record_id: u64,
    source: Source,
    conv: Result<Conversion, FormatError>,
}

#[derive(Debug)]
enum Source {
    Stored(Field),
    /// Virtual master or virtual data channel: raw value = record index.
    Index,
    Refused(FormatError),
}

/// Where a numeric value sits in a record (offsets after the record id).
#[derive(Debug, Clone, Copy)]
struct Field {
    byte_offset: usize,
    kind: FieldKind,
}

impl Field {
    /// The bytes of the record (after the id) the value is read from.
    fn bytes(&self) -> std::ops::Range<usize> {
        let n = match self.kind {
            FieldKind::U8 | FieldKind::I8 => 1,
            FieldKind::U16Le | FieldKind::I16Le => 2,
            FieldKind::F32Le | FieldKind::F32Be | FieldKind::U32Le | FieldKind::I32Le => 4,
            FieldKind::F64Le | FieldKind::F64Be | FieldKind::U64Le | FieldKind::I64Le => 8,
            FieldKind::Bits { nbytes, .. } => nbytes,
        };
        self.byte_offset..self.byte_offset + n
    }
}

#[derive(Debug, Clone, Copy)]
enum FieldKind {
    F64Le,
    F32Le,
    F64Be,
    F32Be,
    U8,
    I8,
    U16Le,
    I16Le,
    U32Le,
    I32Le,
    U64Le,
    I64Le,
    Bits {
        bit_offset: u32,
        bit_count: u32,
        nbytes: usize,
        signed: bool,
        big_endian: bool,
    },
}

/// A channel conversion (CC block) that yields numbers.
#[derive(Debug, Clone)]
enum Conversion {
    Identity,
    /// `x·a + b` (asammdf's order of operations, so results match bit for bit).
    Linear {
        a: f64,
        b: f64,
    },
    /// `(p1x² + p2x + p3) / (p4x² + p5x + p6)`.
    Rational([f64; 6]),
    /// Value-to-value table, keys ascending; `interpolate` as numpy's `interp`, otherwise the
    /// nearest key (the lower one on a tie), as asammdf.
    Table {
        keys: Vec<f64>,
        values: Vec<f64>,
        interpolate: bool,
    },
}

impl Conversion {
    fn apply(&self, xs: &mut [f64]) {
        match self {
            Conversion::Identity => {}
            Conversion::Linear { a, b } => xs.iter_mut().for_each(|x| *x = *x * a + b),
            Conversion::Rational([p1, p2, p3, p4, p5, p6]) => {
                if (*p1, *p3, *p4, *p5) == (0.0, 0.0, 0.0, 0.0) {
                    // A pure scale; asammdf computes x·(p2/p6), so do the same.
                    let k = p2 / p6;
                    xs.iter_mut().for_each(|x| *x *= k);
                } else {
                    xs.iter_mut().for_each(|x| {
                        let v = *x;
                        *x = (p1 * (v * v) + p2 * v + p3) / (p4 * (v * v) + p5 * v + p6);
                    });
                }
            }
            Conversion::Table {
                keys,
                values,
                interpolate,
            } => xs
                .iter_mut()
                .for_each(|x| *x = table(keys, values, *interpolate, *x)),
        }
    }
}

/// Looks `x` up in a sorted, non-empty key table.
fn table(keys: &[f64], values: &[f64], interpolate: bool, x: f64) -> f64 {
    let n = keys.len().min(values.len());
    if n == 0 || x.is_nan() {
        return f64::NAN;
    }
    let last = n - 1;
    if interpolate {
        if x <= keys[0] {
            return values[0];
        }
        if x >= keys[last] {
            return values[last];
        }
        // keys[j] <= x < keys[j + 1]
        let j = keys[..n]
            .partition_point(|k| *k <= x)
            .saturating_sub(1)
            .min(last - 1);
        let slope = (values[j + 1] - values[j]) / (keys[j + 1] - keys[j]);
        slope * (x - keys[j]) + values[j]
    } else {
        let hi = keys[..n].partition_point(|k| *k < x).min(last);
        let lo = hi.saturating_sub(1);
        if (x - keys[hi]).abs() >= (x - keys[lo]).abs() {
            values[lo]
        } else {
            values[hi]
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Block access

/// A parsed block header with its link and data sections.
struct Block<'a> {
    addr: u64,
    id: [u8; 2],
    links: &'a [u8],
    data: &'a [u8],
}

impl<'a> Block<'a> {
    fn place(&self) -> String {
        block_place(self.id, self.addr)
    }
    /// Link `i`, or 0 (nil) when the block has fewer links.
    fn link(&self, i: usize) -> u64 {
        le_u64(self.links, i * 8)
    }
    fn link_count(&self) -> usize {
        self.links.len() / 8
    }
    /// Fails unless the data section holds at least `n` bytes.
    fn need(&self, n: usize) -> Result<(), FormatError> {
        if self.data.len() < n {
            return Err(FormatError::at(
                self.place(),
                format!(
                    "the block's data section has {} bytes, at least {n} are required; the file \
                     is damaged",
                    self.data.len()
                ),
            ));
        }
        Ok(())
    }
}

fn block_place(id: [u8; 2], addr: u64) -> String {
    format!("block {} at byte {addr:#x}", String::from_utf8_lossy(&id))
}

struct Parser<'a> {
    buf: &'a [u8],
    limit: u64,
    visited: HashSet<u64>,
    cg_counter: usize,
    channels: Vec<ChannelInfo>,
    specs: Vec<ChannelSpec>,
    groups: Vec<DataGroup>,
}

/// A channel group being indexed, for the CN walk.
struct CgCtx {
    dg: usize,
    record_id: u64,
    data_bytes: usize,
    cycles: u64,
    group_name: String,
    /// Index of the first channel of this group in `channels`.
    first: usize,
}

impl<'a> Parser<'a> {
    fn new(buf: &'a [u8]) -> Self {
        Self {
            buf,
            limit: data_limit(buf.len()),
            visited: HashSet::new(),
            cg_counter: 0,
            channels: Vec::new(),
            specs: Vec::new(),
            groups: Vec::new(),
        }
    }

    /// Reads the block at `addr`, which must have one of the ids in `expect` (`b"CN"` …).
    fn block(&self, addr: u64, expect: &[&[u8; 2]]) -> Result<Block<'a>, FormatError> {
        let place = || format!("block at byte {addr:#x}");
        let start = usize::try_from(addr)
            .ok()
            .filter(|s| {
                s.checked_add(HEADER_LEN)
                    .is_some_and(|e| e <= self.buf.len())
            })
            .ok_or_else(|| {
                FormatError::at(
                    place(),
                    format!(
                        "a link points to byte {addr:#x}, outside the file of {} bytes; the \
                         file is truncated or damaged",
                        self.buf.len()
                    ),
                )
            })?;
        let h = &self.buf[start..start + HEADER_LEN];
        if &h[0..2] != b"##" {
            return Err(FormatError::at(
                place(),
                "a link points to something that is not an MDF block (no `##` id); the file is \
                 damaged",
            ));
        }
        let id = [h[2], h[3]];
        if !expect.iter().any(|e| **e == id) {
            let want: Vec<String> = expect
                .iter()
                .map(|e| format!("##{}", String::from_utf8_lossy(*e)))
                .collect();
            return Err(FormatError::at(
                block_place(id, addr),
                format!(
                    "expected a {} block here, found ##{}",
                    want.join(" or "),
                    String::from_utf8_lossy(&id)
                ),
            ));
        }
        let length = le_u64(h, 8);
        let link_count = le_u64(h, 16);
        let links_end = link_count
            .checked_mul(8)
            .and_then(|l| l.checked_add(HEADER_LEN as u64))
            .filter(|e| *e <= length);
        let end = (addr as u128) + (length as u128);
        let (Some(links_end), true) = (links_end, end <= self.buf.len() as u128) else {
            return Err(FormatError::at(
                block_place(id, addr),
                format!(
                    "the block claims {length} bytes with {link_count} links, which does not fit \
                     the block or the file of {} bytes; the file is truncated or damaged",
                    self.buf.len()
                ),
            ));
        };
        let block = &self.buf[start..start + length as usize];
        Ok(Block {
            addr,
            id,
            links: &block[HEADER_LEN..links_end as usize],
            data: &block[links_end as usize..],
        })
    }

    /// Marks `addr` as visited; a second visit means a cyclic or shared chain.
    fn visit(&mut self, addr: u64, what: &str) -> Result<(), FormatError> {
        if !self.visited.insert(addr) {
            return Err(FormatError::at(
                format!("block {what} at byte {addr:#x}"),
                format!(
                    "this {what} block is reached twice (a cyclic or shared link chain); the file \
                     is damaged"
                ),
            ));
        }
        Ok(())
    }

    /// The text of a TX or MD block (first `<TX>` element of an MD), empty for nil.
    fn text(&self, addr: u64) -> Result<String, FormatError> {
        if addr == 0 {
            return Ok(String::new());
        }
        let b = self.block(addr, &[b"TX", b"MD"])?;
        let raw = b.data.split(|c| *c == 0).next().unwrap_or(&[]);
        let s = String::from_utf8_lossy(raw);
        if b.id == *b"MD" {
            // An MD unit or name is XML; its plain text is in the first <TX> element.
            if let (Some(a), Some(z)) = (s.find("<TX>"), s.find("</TX>"))
                && a + 4 <= z
            {
                return Ok(s[a + 4..z].trim().to_string());
            }
            return Ok(String::new());
        }
        Ok(s.into_owned())
    }

    fn parse(mut self) -> Result<Mdf4<'a>, FormatError> {
        let buf = self.buf;
        if buf.len() >= 8 && buf.starts_with(b"UnFinMF") {
            return Err(FormatError::at(
                "block ID at byte 0x0",
                "this MDF file was not finalized by its logger (`UnFinMF`): its sample counts \
                 cannot be trusted; finalize it (e.g. asammdf's MDF(path).save) and upload again",
            ));
        }
        if !looks_like_mdf4(buf) {
            return Err(FormatError::at(
                "block ID at byte 0x0",
                "not an MDF 4.x file: it must start with `MDF     ` and a version 4.00–4.99 \
                 (MDF 3 files must be converted to MDF 4 first)",
            ));
        }
        let hd = self.block(HD_ADDR, &[b"HD"])?;
        let mut dg_addr = hd.link(0);
        while dg_addr != 0 {
            self.visit(dg_addr, "DG")?;
            let dg = self.block(dg_addr, &[b"DG"])?;
            dg.need(1)?;
            dg_addr = dg.link(0);
            self.data_group(&dg)?;
        }
        Ok(Mdf4 {
            buf,
            channels: self.channels,
            specs: self.specs,
            groups: self.groups,
        })
    }

    fn data_group(&mut self, dg: &Block<'a>) -> Result<(), FormatError> {
        let rec_id_size = usize::from(dg.data[0]);
        if ![0, 1, 2, 4, 8].contains(&rec_id_size) {
            return Err(FormatError::at(
                dg.place(),
                format!("record id size {rec_id_size} is not one of 0, 1, 2, 4, 8"),
            ));
        }
        let dg_index = self.groups.len();
        let mut layouts = Vec::new();
        let mut cg_addr = dg.link(1);
        let mut pending = Vec::new();
        while cg_addr != 0 {
            self.visit(cg_addr, "CG")?;
            let cg = self.block(cg_addr, &[b"CG"])?;
            cg.need(32)?;
            cg_addr = cg.link(0);
            let record_id = le_u64(cg.data, 0);
            let cycles = le_u64(cg.data, 8);
            let flags = le_u16(cg.data, 16);
            let data_bytes = le_u32(cg.data, 24) as usize;
            let inval_bytes = le_u32(cg.data, 28) as usize;
            if layouts.iter().any(|l: &Layout| l.record_id == record_id) && rec_id_size > 0 {
                return Err(FormatError::at(
                    cg.place(),
                    format!("record id {record_id} is used by two channel groups of one DG"),
                ));
            }
            let vlsd = flags & 1 == 1;
            layouts.push(Layout {
                record_id,
                size: (!vlsd).then_some(data_bytes + inval_bytes),
                cycles,
            });
            if vlsd {
                // A VLSD channel group only stores another group's variable-length values.
                continue;
            }
            let n = self.cg_counter;
            self.cg_counter += 1;
            let acq = self.text(cg.link(2))?;
            let group_name = if acq.is_empty() {
                format!("CG{n}")
            } else {
                acq
            };
            pending.push((cg.link(1), record_id, data_bytes, cycles, group_name));
        }
        if layouts.len() > 1 && rec_id_size == 0 {
            return Err(FormatError::at(
                dg.place(),
                "several channel groups share this data group but records carry no record id; \
                 the file is damaged",
            ));
        }
        let frags = self
            .data_chain(dg.link(2))
            .and_then(|f| check_counts(dg, rec_id_size, &layouts, &f, self.limit).map(|()| f));
        self.groups.push(DataGroup {
            addr: dg.addr,
            rec_id_size,
            layouts,
            frags,
        });
        for (cn_first, record_id, data_bytes, cycles, group_name) in pending {
            let ctx = CgCtx {
                dg: dg_index,
                record_id,
                data_bytes,
                cycles,
                group_name,
                first: self.channels.len(),
            };
            self.channel_chain(cn_first, &ctx, 0)?;
            self.assign_time(&ctx);
        }
        Ok(())
    }

    /// Walks a CN chain (and structure compositions below it, up to a small depth).
    fn channel_chain(&mut self, first: u64, ctx: &CgCtx, depth: u32) -> Result<(), FormatError> {
        let mut cn_addr = first;
        while cn_addr != 0 {
            self.visit(cn_addr, "CN")?;
            let cn = self.block(cn_addr, &[b"CN"])?;
            cn.need(72)?;
            cn_addr = cn.link(0);
            if self.channels.len() >= MAX_CHANNELS {
                return Err(FormatError::at(
                    cn.place(),
                    format!("more than {MAX_CHANNELS} channels; refusing the file"),
                ));
            }
            self.channel(&cn, ctx)?;
            let composition = cn.link(1);
            if composition != 0 && depth < 4 {
                let child = self.block(composition, &[b"CN", b"CA"])?;
                if child.id == *b"CN" {
                    // A structure: its members are ordinary channels of the same record.
                    self.channel_chain(composition, ctx, depth + 1)?;
                }
            }
        }
        Ok(())
    }

    fn channel(&mut self, cn: &Block<'a>, ctx: &CgCtx) -> Result<(), FormatError> {
        let name = self.text(cn.link(2))?;
        let place = cn.place();
        let d = cn.data;
        let (cn_type, sync_type, data_type, bit_offset) = (d[0], d[1], d[2], d[3]);
        let byte_offset = le_u32(d, 4) as usize;
        let bit_count = le_u32(d, 8);
        let cc_addr = cn.link(4);
        let (conv, cc_unit) = if cc_addr == 0 {
            (Ok(Conversion::Identity), String::new())
        } else {
            let cc = self.block(cc_addr, &[b"CC"])?;
            let unit = self.text(cc.link(1))?;
            (conversion(&cc, &name), unit)
        };
        let mut unit = self.text(cn.link(6))?;
        if unit.is_empty() {
            unit = cc_unit;
        }
        let refuse = |what: String| {
            Source::Refused(FormatError::at(
                place.clone(),
                format!("channel '{name}': {what}"),
            ))
        };
        let mut source = match cn_type {
            0 | 2 | 4 => field(
                data_type,
                bit_offset,
                bit_count,
                byte_offset,
                ctx.data_bytes,
            )
            .map_or_else(refuse, Source::Stored),
            3 | 6 => Source::Index,
            1 => refuse(
                "variable-length (VLSD) values are not read; only numeric channels are".into(),
            ),
            5 => refuse("maximum-length values are not read; only numeric channels are".into()),
            t => refuse(format!("channel type {t} is not supported")),
        };
        if cn.link(1) != 0
            && self.block(cn.link(1), &[b"CA"]).is_ok()
            && !matches!(source, Source::Refused(_))
        {
            source = refuse("array channels (##CA) are not read".into());
        }
        if ctx.cycles > 0 && matches!(source, Source::Index) {
            // Virtual channels have no stored bytes, so the data check did not bound them.
            if ctx.cycles > self.limit / 8 {
                source = refuse(format!(
                    "{} virtual samples exceed the limit of {}",
                    ctx.cycles,
                    self.limit / 8
                ));
            }
        }
        let is_master = matches!(cn_type, 2 | 3);
        self.channels.push(ChannelInfo {
            name: name.clone(),
            group: ctx.group_name.clone(),
            unit,
            len: usize::try_from(ctx.cycles).unwrap_or(usize::MAX),
            // Fixed up by `assign_time` once the whole group is known.
            time: if is_master && sync_type == 1 {
                TimeBase::IsMaster
            } else {
                TimeBase::None
            },
        });
        self.specs.push(ChannelSpec {
            name,
            place,
            dg: ctx.dg,
            record_id: ctx.record_id,
            source,
            conv,
        });
        Ok(())
    }

    /// Points every non-master channel of the group at the group's time master, if any.
    /// Angle or distance masters are not time, so their groups get `TimeBase::None`.
    fn assign_time(&mut self, ctx: &CgCtx) {
        let group = ctx.first..self.channels.len();
        let master = group
            .clone()
            .find(|i| self.channels[*i].time == TimeBase::IsMaster);
        if let Some(m) = master {
            for i in group {
                if i != m {
                    self.channels[i].time = TimeBase::Master(m);
                }
            }
        }
    }

    /// Collects the data blocks of a DG's chain (`##DT`, `##DZ`, `##DL` lists, `##HL`).
    fn data_chain(&mut self, addr: u64) -> Result<Vec<Fragment>, FormatError> {
        let mut frags = Vec::new();
        if addr == 0 {
            return Ok(frags);
        }
        let first = self.block(addr, &[b"DT", b"DZ", b"DL", b"HL", b"DV", b"DI", b"RD"])?;
        let mut dl_addr = match &first.id {
            b"HL" => first.link(0),
            b"DL" => addr,
            _ => {
                frags.push(self.fragment(&first)?);
                return Ok(frags);
            }
        };
        while dl_addr != 0 {
            self.visit(dl_addr, "DL")?;
            let dl = self.block(dl_addr, &[b"DL"])?;
            dl.need(8)?;
            dl_addr = dl.link(0);
            let count = le_u32(dl.data, 4) as usize;
            if count > dl.link_count().saturating_sub(1) {
                return Err(FormatError::at(
                    dl.place(),
                    format!(
                        "the list claims {count} data blocks but has only {} links",
                        dl.link_count().saturating_sub(1)
                    ),
                ));
            }
            for i in 0..count {
                let a = dl.link(1 + i);
                if a == 0 {
                    continue;
                }
                // A data block listed twice would let a small file pose as a huge one.
                self.visit(a, "data")?;
                let b = self.block(a, &[b"DT", b"DZ", b"DV", b"DI", b"RD"])?;
                frags.push(self.fragment(&b)?);
            }
        }
        Ok(frags)
    }

    fn fragment(&self, b: &Block<'a>) -> Result<Fragment, FormatError> {
        let start = (b.data.as_ptr() as usize) - (self.buf.as_ptr() as usize);
        match &b.id {
            b"DT" => Ok(Fragment {
                addr: b.addr,
                start,
                len: b.data.len(),
                deflate: None,
            }),
            b"DZ" => {
                b.need(24)?;
                let org_type = &b.data[0..2];
                let zip_type = b.data[2];
                let columns = le_u32(b.data, 4) as usize;
                let org_len = le_u64(b.data, 8);
                let comp_len = le_u64(b.data, 16);
                if org_type != b"DT" {
                    return Err(FormatError::at(
                        b.place(),
                        format!(
                            "compressed ##{} data is not supported; only compressed ##DT",
                            String::from_utf8_lossy(org_type)
                        ),
                    ));
                }
                let avail = (b.data.len() - 24) as u64;
                if comp_len > avail {
                    return Err(FormatError::at(
                        b.place(),
                        format!(
                            "claims {comp_len} compressed bytes but the block holds {avail}; the \
                             file is truncated or damaged"
                        ),
                    ));
                }
                if org_len
                    > comp_len
                        .saturating_mul(MAX_DEFLATE_RATIO)
                        .saturating_add(1024)
                    || org_len > self.limit
                {
                    return Err(FormatError::at(
                        b.place(),
                        format!(
                            "claims {org_len} bytes inflated from {comp_len}, more than deflate \
                             can produce or than the limit of {} bytes",
                            self.limit
                        ),
                    ));
                }
                let transpose = match zip_type {
                    0 => None,
                    1 if columns > 0 => Some(columns),
                    1 => {
                        return Err(FormatError::at(
                            b.place(),
                            "transposed deflate with 0 columns",
                        ));
                    }
                    z => {
                        return Err(FormatError::at(
                            b.place(),
                            format!("compression type {z} is unknown (0 deflate, 1 transposed)"),
                        ));
                    }
                };
                Ok(Fragment {
                    addr: b.addr,
                    start: start + 24,
                    len: comp_len as usize,
                    deflate: Some((org_len as usize, transpose)),
                })
            }
            other => Err(FormatError::at(
                b.place(),
                format!(
                    "##{} data blocks (column-oriented or reduction data, MDF 4.2) are not \
                     supported; save the file as MDF 4.10 with row-oriented ##DT data",
                    String::from_utf8_lossy(other)
                ),
            )),
        }
    }
}

/// Checks `cycles × record size` of every channel group against the bytes the data chain
/// holds, so that no later allocation trusts a lying count.
fn check_counts(
    dg: &Block<'_>,
    rec_id_size: usize,
    layouts: &[Layout],
    frags: &[Fragment],
    limit: u64,
) -> Result<(), FormatError> {
    let held = frags
        .iter()
        .try_fold(0u64, |acc, f| {
            acc.checked_add(f.out_len()).filter(|t| *t <= limit)
        })
        .ok_or_else(|| {
            FormatError::at(
                dg.place(),
                format!("the data group's blocks hold more than the limit of {limit} bytes"),
            )
        })?;
    let mut need: u128 = 0;
    for l in layouts {
        // A VLSD record is at least its id and its u32 length.
        let rec = (rec_id_size + l.size.unwrap_or(4)) as u128;
        need = need.saturating_add(u128::from(l.cycles) * rec);
        if rec == 0 && u128::from(l.cycles) > u128::from(limit / 8) {
            need = u128::MAX;
        }
    }
    if need > u128::from(held) {
        return Err(FormatError::at(
            dg.place(),
            format!(
                "the channel groups declare records of {} bytes in all but the data blocks hold \
                 only {held} bytes; the file is truncated or was not finalized",
                if need == u128::MAX {
                    "too many".to_string()
                } else {
                    need.to_string()
                }
            ),
        ));
    }
    Ok(())
}

/// How a numeric channel's value is stored, or why it cannot be read.
fn field(
    data_type: u8,
    bit_offset: u8,
    bit_count: u32,
    byte_offset: usize,
    data_bytes: usize,
) -> Result<Field, String> {
    let bit_offset = u32::from(bit_offset);
    if bit_offset > 7 {
        return Err(format!("bit offset {bit_offset} is over 7"));
    }
    // A hostile bit count (up to u32::MAX) must not overflow: no channel is wider than a
    // record, which this bounds before anything else is computed from it.
    let Some(total_bits) = bit_offset.checked_add(bit_count) else {
        return Err(format!("a bit count of {bit_count} is not valid"));
    };
    let nbytes = total_bits.div_ceil(8) as usize;
    if byte_offset
        .checked_add(nbytes)
        .is_none_or(|e| e > data_bytes)
    {
        return Err(format!(
            "its {bit_count} bits at byte {byte_offset} lie outside the record of {data_bytes} \
             bytes"
        ));
    }
    let aligned = bit_offset == 0;
    let kind = match (data_type, bit_count) {
        (0..=3, 1..=64) => {
            let signed = data_type >= 2;
            let big_endian = data_type % 2 == 1;
            match (aligned, big_endian, signed, bit_count) {
                (true, _, false, 8) => FieldKind::U8,
                (true, _, true, 8) => FieldKind::I8,
                (true, false, false, 16) => FieldKind::U16Le,
                (true, false, true, 16) => FieldKind::I16Le,
                (true, false, false, 32) => FieldKind::U32Le,
                (true, false, true, 32) => FieldKind::I32Le,
                (true, false, false, 64) => FieldKind::U64Le,
                (true, false, true, 64) => FieldKind::I64Le,
                (_, true, _, _) if !aligned || !bit_count.is_multiple_of(8) => {
                    return Err("big-endian integers off byte boundaries are not supported".into());
                }
                _ => FieldKind::Bits {
                    bit_offset,
                    bit_count,
                    nbytes,
                    signed,
                    big_endian,
                },
            }
        }
        (0..=3, _) => return Err(format!("an integer of {bit_count} bits is not valid")),
        (4 | 5, 32 | 64) if !aligned => {
            return Err("floats must start on a byte boundary".into());
        }
        (4, 64) => FieldKind::F64Le,
        (4, 32) => FieldKind::F32Le,
        (5, 64) => FieldKind::F64Be,
        (5, 32) => FieldKind::F32Be,
        (4 | 5, 16) => return Err("half-precision floats are not supported".into()),
        (4 | 5, b) => return Err(format!("a float of {b} bits is not valid")),
        (6..=9, _) => return Err("string channels are not read; only numeric channels".into()),
        (10..=12, _) => {
            return Err("byte-array/MIME channels are not read; only numeric channels".into());
        }
        (t, _) => return Err(format!("data type {t} is not supported")),
    };
    Ok(Field { byte_offset, kind })
}

/// The numeric conversion of a CC block, or why it is refused (naming the channel).
fn conversion(cc: &Block<'_>, channel: &str) -> Result<Conversion, FormatError> {
    let refuse = |what: String| {
        Err(FormatError::at(
            cc.place(),
            format!("channel '{channel}': {what}"),
        ))
    };
    cc.need(24)?;
    let cc_type = cc.data[0];
    let val_count = usize::from(le_u16(cc.data, 6));
    cc.need(24 + 8 * val_count)?;
    let vals: Vec<f64> = (0..val_count)
        .map(|i| le_f64(cc.data, 24 + 8 * i))
        .collect();
    match cc_type {
        0 => Ok(Conversion::Identity),
        1 if val_count >= 2 => {
            let (b, a) = (vals[0], vals[1]);
            // asammdf leaves values alone for (1, 0); so must we (x·1 + 0 turns -0 into +0).
            if (a, b) == (1.0, 0.0) {
                Ok(Conversion::Identity)
            } else {
                Ok(Conversion::Linear { a, b })
            }
        }
        2 if val_count >= 6 => Ok(Conversion::Rational([
            vals[0], vals[1], vals[2], vals[3], vals[4], vals[5],
        ])),
        1 | 2 => refuse(format!(
            "conversion type {cc_type} with only {val_count} parameters"
        )),
        3 => refuse(
            "algebraic (formula) conversions are not supported; save the channel with its \
             physical values or a linear/rational conversion"
                .into(),
        ),
        4 | 5 if val_count >= 2 && val_count % 2 == 0 => {
            let keys: Vec<f64> = vals.iter().step_by(2).copied().collect();
            let values: Vec<f64> = vals.iter().skip(1).step_by(2).copied().collect();
            if !keys.windows(2).all(|w| w[0] <= w[1]) {
                return refuse("value-to-value table keys are not ascending".into());
            }
            Ok(Conversion::Table {
                keys,
                values,
                interpolate: cc_type == 4,
            })
        }
        4 | 5 => refuse(format!("value table with {val_count} parameters")),
        6 => refuse("value-range-to-value conversions are not supported".into()),
        7..=11 => refuse(format!(
            "conversion type {cc_type} maps values to text; only numeric conversions are read"
        )),
        t => refuse(format!("conversion type {t} is unknown")),
    }
}

// ---------------------------------------------------------------------------------------------
// Record streaming

/// The byte stream of a data chain, one fragment at a time (DZ blocks inflated on the fly).
struct Chunks<'a, 'f> {
    buf: &'a [u8],
    frags: &'f [Fragment],
}

/// One fragment's bytes: in record order, or still transposed (`rows × cols` bytes column by
/// column, then a tail of fewer than `cols` bytes in record order).
enum Piece<'x> {
    Rows(&'x [u8]),
    Columns { data: &'x [u8], cols: usize },
}

impl Chunks<'_, '_> {
    /// Calls `f` with each fragment's bytes until it returns `false`.
    fn for_each(&self, mut f: impl FnMut(Piece<'_>) -> bool) -> Result<(), FormatError> {
        for frag in self.frags {
            let raw = self
                .buf
                .get(frag.start..frag.start.saturating_add(frag.len))
                .ok_or_else(|| {
                    FormatError::at(block_place(*b"DT", frag.addr), "data outside the file")
                })?;
            let go_on = match frag.deflate {
                None => f(Piece::Rows(raw)),
                Some((org_len, None)) => f(Piece::Rows(&inflate(frag.addr, raw, org_len)?)),
                Some((org_len, Some(cols))) => f(Piece::Columns {
                    data: &inflate(frag.addr, raw, org_len)?,
                    cols,
                }),
            };
            if !go_on {
                break;
            }
        }
        Ok(())
    }

    /// As [`Chunks::for_each`], with transposed fragments put back into record order.
    fn for_each_rows(&self, mut f: impl FnMut(&[u8]) -> bool) -> Result<(), FormatError> {
        self.for_each(|piece| match piece {
            Piece::Rows(r) => f(r),
            Piece::Columns { data, cols } => f(&untranspose(data, cols)),
        })
    }
}

/// Inflates a DZ payload to exactly `org_len` bytes.
fn inflate(addr: u64, raw: &[u8], org_len: usize) -> Result<Vec<u8>, FormatError> {
    let place = || block_place(*b"DZ", addr);
    // The limit stops a deflate bomb at the size the block declared (itself bounded).
    let out =
        miniz_oxide::inflate::decompress_to_vec_zlib_with_limit(raw, org_len).map_err(|e| {
            FormatError::at(
                place(),
                format!(
                    "the compressed data does not inflate to the declared {org_len} bytes: {e:?}"
                ),
            )
        })?;
    if out.len() != org_len {
        return Err(FormatError::at(
            place(),
            format!(
                "inflates to {} bytes, the block declares {org_len}",
                out.len()
            ),
        ));
    }
    Ok(out)
}

/// Undoes the MDF transposition: `rows × cols` bytes stored column by column; the remainder
/// that does not fill a row follows untransposed.
fn untranspose(data: &[u8], cols: usize) -> Vec<u8> {
    let rows = data.len() / cols.max(1);
    let mut rec = vec![0u8; data.len()];
    if rows > 0 {
        for (c, column) in data[..rows * cols].chunks_exact(rows).enumerate() {
            for (r, byte) in column.iter().enumerate() {
                rec[r * cols + c] = *byte;
            }
        }
    }
    rec[rows * cols..].copy_from_slice(&data[rows * cols..]);
    rec
}

/// Feeds the records of a sorted data group (fixed stride) to `sink`, without the record id.
/// `field` is the byte range (after the id) the sink reads: from a transposed block only those
/// columns are gathered, instead of untransposing the whole block.
fn walk_sorted(
    chunks: &Chunks<'_, '_>,
    group: &DataGroup,
    field: std::ops::Range<usize>,
    mut sink: impl FnMut(&[u8]) -> bool,
) -> Result<(), FormatError> {
    let id = group.rec_id_size;
    let stride = id + group.layouts.first().and_then(|l| l.size).unwrap_or(0);
    if stride == 0 || field.end + id > stride {
        return Ok(());
    }
    // A record split between two blocks is glued together here.
    let mut carry: Vec<u8> = Vec::with_capacity(stride);
    let mut scratch: Vec<u8> = Vec::new();
    let mut rows_of = |mut c: &[u8], carry: &mut Vec<u8>| {
        if !carry.is_empty() {
            let take = (stride - carry.len()).min(c.len());
            carry.extend_from_slice(&c[..take]);
            c = &c[take..];
            if carry.len() < stride {
                return true;
            }
            if !sink(&carry[id..]) {
                return false;
            }
            carry.clear();
        }
        let mut recs = c.chunks_exact(stride);
        for r in &mut recs {
            if !sink(&r[id..]) {
                return false;
            }
        }
        carry.extend_from_slice(recs.remainder());
        true
    };
    chunks.for_each(|piece| match piece {
        Piece::Rows(c) => rows_of(c, &mut carry),
        Piece::Columns { data, cols } if cols == stride && carry.is_empty() => {
            let rows = data.len() / stride;
            scratch.resize(stride, 0);
            let (lo, hi) = (id + field.start, id + field.end);
            for r in 0..rows {
                for k in lo..hi {
                    scratch[k] = data[k * rows + r];
                }
                if !rows_of(&scratch, &mut carry) {
                    return false;
                }
            }
            rows_of(&data[rows * stride..], &mut carry)
        }
        Piece::Columns { data, cols } => rows_of(&untranspose(data, cols), &mut carry),
    })
}

/// Feeds the records with `target` id of an unsorted data group to `sink`, without the id.
fn walk_unsorted(
    chunks: &Chunks<'_, '_>,
    group: &DataGroup,
    target: u64,
    mut sink: impl FnMut(&[u8]) -> bool,
) -> Result<(), FormatError> {
    let id_size = group.rec_id_size;
    #[derive(Clone, Copy)]
    enum State {
        /// Reading a record id (bytes so far in `head`).
        Id,
        /// Reading a VLSD record's u32 length.
        Len,
        /// Inside a record body with `left` bytes to go; `keep` for the target group.
        Body { left: usize, keep: bool },
    }
    let mut state = State::Id;
    let mut head: Vec<u8> = Vec::with_capacity(8);
    let mut body: Vec<u8> = Vec::new();
    let mut bad: Option<FormatError> = None;
    chunks.for_each_rows(|c| {
        let mut pos = 0;
        while pos < c.len() {
            match state {
                State::Id | State::Len => {
                    let want = if matches!(state, State::Id) {
                        id_size
                    } else {
                        4
                    };
                    let take = (want - head.len()).min(c.len() - pos);
                    head.extend_from_slice(&c[pos..pos + take]);
                    pos += take;
                    if head.len() < want {
                        return true;
                    }
                    let mut v = [0u8; 8];
                    v[..want].copy_from_slice(&head);
                    let value = u64::from_le_bytes(v);
                    head.clear();
                    if matches!(state, State::Len) {
                        state = State::Body {
                            left: value as usize,
                            keep: false,
                        };
                        continue;
                    }
                    match group.layouts.iter().find(|l| l.record_id == value) {
                        Some(Layout { size: None, .. }) => state = State::Len,
                        Some(Layout {
                            size: Some(size), ..
                        }) => {
                            state = State::Body {
                                left: *size,
                                keep: value == target,
                            };
                            body.clear();
                        }
                        None => {
                            bad = Some(FormatError::at(
                                format!("block DG at byte {:#x}", group.addr),
                                format!(
                                    "the data holds a record id {value} that no channel group \
                                     of this data group declares; the file is damaged"
                                ),
                            ));
                            return false;
                        }
                    }
                }
                State::Body { left, keep } => {
                    let avail = c.len() - pos;
                    if keep && body.is_empty() && avail >= left {
                        // Whole record in this chunk: no copy.
                        let go_on = sink(&c[pos..pos + left]);
                        pos += left;
                        state = State::Id;
                        if !go_on {
                            return false;
                        }
                        continue;
                    }
                    let take = left.min(avail);
                    if keep {
                        body.extend_from_slice(&c[pos..pos + take]);
                    }
                    pos += take;
                    if take < left {
                        state = State::Body {
                            left: left - take,
                            keep,
                        };
                        return true;
                    }
                    state = State::Id;
                    if keep {
                        let go_on = sink(&body);
                        body.clear();
                        if !go_on {
                            return false;
                        }
                    }
                }
            }
            if let State::Body { left: 0, keep } = state {
                // Zero-length records (empty VLSD values, data-less groups).
                state = State::Id;
                if keep && !sink(&[]) {
                    return false;
                }
            }
        }
        true
    })?;
    bad.map_or(Ok(()), Err)
}
