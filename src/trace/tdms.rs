//! NI TDMS files (LabVIEW, DAQmx logging) as a [`Recording`].
//!
//! [`open`] walks the segments of a whole file held in memory and builds an index: the objects
//! (root, groups, channels) with their properties, and for every segment which channels have
//! raw data where. Nothing is decoded until [`Recording::read`] asks for one channel, which then
//! reads its values straight out of the borrowed bytes.
//!
//! The semantics follow npTDMS (the reference the fixtures are checked against): object lists
//! carried over between segments, raw data index reuse, chunked segments, interleaved data,
//! DAQmx format-changing and digital-line scalers, and the `NI_Scale[n]` chain. Where npTDMS
//! warns and guesses, this reader refuses with the segment: a trace that is quietly shorter or
//! unscaled would give a wrong rolling-resistance coefficient rather than an error.
//!
//! Uploads are untrusted. Every length read from the file is checked against the bytes that are
//! actually there before anything is allocated or sliced, and the index is bounded: at most
//! [`entry_budget`] object entries are materialised over all segments, so memory stays a small
//! multiple of the file size whatever the metadata claims.

use std::borrow::Cow;
use std::cell::Cell;
use std::collections::HashMap;

use super::recording::{ChannelInfo, FormatError, Recording, TimeBase};

/// Bytes of a segment's lead-in: tag, ToC mask, version, next-segment and raw-data offsets.
const LEAD_IN_LEN: u64 = 28;
const TAG: &[u8; 4] = b"TDSm";

const TOC_META_DATA: u32 = 1 << 1;
const TOC_NEW_OBJ_LIST: u32 = 1 << 2;
const TOC_INTERLEAVED: u32 = 1 << 5;
const TOC_BIG_ENDIAN: u32 = 1 << 6;
// kTocRawData (1 << 3) and kTocDAQmxRawData (1 << 7) are deliberately not consulted. Like
// npTDMS, the raw data size comes from the two offsets, and whether data is DAQmx comes from the
// objects' index headers: DAQmx writes segments without the DAQmx flag (npTDMS issue #226).

const INDEX_NO_DATA: u32 = 0xFFFF_FFFF;
const INDEX_SAME_AS_PREVIOUS: u32 = 0x0000_0000;
/// DAQmx format changing scaler; the bytes on disk read `69 12 00 00`.
const DAQMX_FORMAT_CHANGING: u32 = 0x0000_1269;
/// DAQmx digital line scaler as DAQmx writes it (`6A 12 00 00`, what npTDMS reads).
const DAQMX_DIGITAL_LINE: u32 = 0x0000_126A;
/// The digital line scaler as NI's format description spells it (`69 13 00 00`); npTDMS notes
/// real files use 0x126A, but both announce the same 17-byte scaler layout.
const DAQMX_DIGITAL_LINE_DOC: u32 = 0x0000_1369;
/// Next-segment offset LabVIEW leaves when it never closed the segment (crash, power loss).
const OFFSET_UNKNOWN: u64 = u64::MAX;

/// `NI_Scale[n]_..._Input_Source` naming the channel's raw data rather than another scale.
const RAW_INPUT_SOURCE: u64 = 0xFFFF_FFFF;
/// More scales than this in a chain, or polynomial coefficients, are refused: no DAQmx task
/// writes more than a handful, and the count comes from the file.
const MAX_SCALES: u64 = 256;
/// Scale evaluations (each one pass over the channel) allowed for one read.
const MAX_SCALE_STEPS: usize = 64;

/// How many object entries (one object listed in one segment's object list, carried over or
/// not) the index may hold for a file of `len` bytes.
///
/// Each entry costs 12 bytes. A segment that lists objects pays at least 12 bytes per object in
/// the file, so only object lists carried over into segments that change a few of them can
/// outgrow the file; half an entry per byte is far above what LabVIEW writes and keeps the index
/// below about six times the file size.
pub fn entry_budget(len: usize) -> u64 {
    (1 << 20) + len as u64 / 2
}

/// Whether `bytes` start like a TDMS file (the `TDSm` tag of the first segment's lead-in).
pub fn looks_like_tdms(bytes: &[u8]) -> bool {
    bytes.starts_with(TAG)
}

/// Indexes a TDMS file: its segments, objects, properties and where each channel's raw data
/// lies. Decodes no samples.
///
/// Refuses a file whose last segment is cut short (`next_segment_offset` past the end of the
/// file): the DAQ was stopped before it closed the file, and a shortened trace must not pass as
/// a whole one. A final segment that LabVIEW never closed (next-segment offset
/// `0xFFFFFFFFFFFFFFFF`) is read to the end of the file when its raw data there is a whole
/// number of chunks, and refused otherwise.
pub fn open(bytes: &[u8]) -> Result<Tdms<'_>, FormatError> {
    Indexer::new(bytes).run()
}

/// An indexed TDMS file borrowing the file's bytes; see [`open`].
#[derive(Debug)]
pub struct Tdms<'a> {
    bytes: &'a [u8],
    channels: Vec<ChannelInfo>,
    /// Per listed channel: its object and how its physical values are computed.
    plans: Vec<Plan>,
    objects: Vec<Object<'a>>,
    indexes: Vec<RawIndex>,
    layouts: Vec<Layout>,
    /// Segments that hold raw data, in file order.
    segments: Vec<Segment>,
}

/// A TDMS data type as a raw data index or property names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum DataType {
    Void,
    I8,
    I16,
    I32,
    I64,
    U8,
    U16,
    U32,
    U64,
    F32,
    F64,
    Bool,
    Timestamp,
    String,
    ComplexF32,
    ComplexF64,
    /// `tdsTypeDAQmxRawData`: the values come from the object's DAQmx scalers.
    DaqmxRaw,
}

impl DataType {
    fn from_code(code: u32) -> Option<Self> {
        Some(match code {
            0 => Self::Void,
            1 => Self::I8,
            2 => Self::I16,
            3 => Self::I32,
            4 => Self::I64,
            5 => Self::U8,
            6 => Self::U16,
            7 => Self::U32,
            8 => Self::U64,
            // 0x19 and 0x1A are the "with unit" floats: the same bytes, the unit in a property.
            9 | 0x19 => Self::F32,
            10 | 0x1A => Self::F64,
            0x20 => Self::String,
            0x21 => Self::Bool,
            0x44 => Self::Timestamp,
            0x0008_000C => Self::ComplexF32,
            0x0010_000D => Self::ComplexF64,
            0xFFFF_FFFF => Self::DaqmxRaw,
            _ => return None,
        })
    }

    /// DAQmx scalers number their types differently from the rest of the format.
    fn from_daqmx_code(code: u32) -> Option<Self> {
        Some(match code {
            0 => Self::U8,
            1 => Self::I8,
            2 => Self::U16,
            3 => Self::I16,
            4 => Self::U32,
            5 => Self::I32,
            6 => Self::U64,
            7 => Self::I64,
            8 => Self::F32,
            9 => Self::F64,
            0xFFFF_FFFF => Self::Timestamp,
            _ => return None,
        })
    }

    /// Bytes per value; `None` for types without a fixed width.
    fn size(self) -> Option<u64> {
        Some(match self {
            Self::I8 | Self::U8 | Self::Bool => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::I64 | Self::U64 | Self::F64 | Self::ComplexF32 => 8,
            Self::Timestamp | Self::ComplexF64 => 16,
            Self::Void | Self::String | Self::DaqmxRaw => return None,
        })
    }

    fn name(self) -> &'static str {
        match self {
            Self::Void => "void",
            Self::I8 => "i8",
            Self::I16 => "i16",
            Self::I32 => "i32",
            Self::I64 => "i64",
            Self::U8 => "u8",
            Self::U16 => "u16",
            Self::U32 => "u32",
            Self::U64 => "u64",
            Self::F32 => "f32",
            Self::F64 => "f64",
            Self::Bool => "boolean",
            Self::Timestamp => "timestamp",
            Self::String => "string",
            Self::ComplexF32 => "complex f32",
            Self::ComplexF64 => "complex f64",
            Self::DaqmxRaw => "DAQmx raw data",
        }
    }
}

/// A property value; only what the reader uses is kept.
#[derive(Debug, Clone)]
enum Prop<'a> {
    Int(i64),
    Uint(u64),
    Float(f64),
    Str(Cow<'a, str>),
    Other,
}

impl Prop<'_> {
    fn as_f64(&self) -> Option<f64> {
        match self {
            Self::Int(v) => Some(*v as f64),
            Self::Uint(v) => Some(*v as f64),
            Self::Float(v) => Some(*v),
            Self::Str(_) | Self::Other => None,
        }
    }

    /// An integer property; floats holding an integer count too (npTDMS applies `int()`).
    fn as_u64(&self) -> Option<u64> {
        match self {
            Self::Int(v) => u64::try_from(*v).ok(),
            Self::Uint(v) => Some(*v),
            Self::Float(v) if v.fract() == 0.0 && *v >= 0.0 && *v < 1.8e19 => Some(*v as u64),
            _ => None,
        }
    }

    fn as_str(&self) -> Option<&str> {
        match self {
            Self::Str(s) => Some(s),
            _ => None,
        }
    }
}

/// What an object path names.
#[derive(Debug, Clone, PartialEq)]
enum PathKind {
    Root,
    Group(String),
    Channel(String, String),
}

#[derive(Debug)]
struct Object<'a> {
    kind: PathKind,
    /// Properties, later segments overriding earlier ones.
    props: HashMap<Cow<'a, str>, Prop<'a>>,
    /// The data type of its first raw data index; later ones must agree.
    data_type: Option<DataType>,
    /// Values over all segments.
    len: u64,
}

/// One DAQmx scaler: where in each raw buffer row its values sit.
#[derive(Debug, Clone, PartialEq)]
struct Scaler {
    data_type: DataType,
    buffer: u32,
    byte_offset: u64,
    /// Bit within the byte for a digital line scaler.
    bit: Option<u8>,
    scale_id: u32,
}

/// An object's raw data index: what one chunk of a segment holds for it.
#[derive(Debug, Clone, PartialEq)]
enum RawIndex {
    Standard {
        data_type: DataType,
        values: u64,
        /// Bytes per chunk (strings give it explicitly).
        bytes: u64,
    },
    Daqmx {
        data_type: DataType,
        values: u64,
        scalers: Vec<Scaler>,
        widths: Vec<u64>,
    },
}

impl RawIndex {
    fn values(&self) -> u64 {
        match self {
            Self::Standard { values, .. } | Self::Daqmx { values, .. } => *values,
        }
    }

    fn data_type(&self) -> DataType {
        match self {
            Self::Standard { data_type, .. } | Self::Daqmx { data_type, .. } => *data_type,
        }
    }
}

const NO_INDEX: u32 = u32::MAX;

/// One object in a segment's object list.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Entry {
    obj: u32,
    /// Into [`Tdms::indexes`], [`NO_INDEX`] when it never had one.
    index: u32,
    has_data: bool,
}

/// How interleaved rows are laid out for an object list, if they can be.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Interleave {
    /// Every data object sized and with the same count: rows of this many bytes.
    Rows(u64),
    /// A single unsized (string) object, which npTDMS reads contiguously despite the flag.
    Contiguous,
    Impossible(&'static str),
}

/// An object list with its chunk geometry; shared by every segment that reuses it.
#[derive(Debug)]
struct Layout {
    entries: Vec<Entry>,
    /// Bytes of one chunk (all data objects' values once).
    chunk_bytes: u64,
    daqmx: bool,
    /// DAQmx raw buffers in order: (rows per chunk, row width in bytes).
    buffers: Vec<(u64, u64)>,
    interleave: Interleave,
    /// Whole chunks over all segments using this layout, for the channel lengths.
    full_chunks: u64,
}

#[derive(Debug, Clone, Copy)]
struct Segment {
    ordinal: usize,
    position: u64,
    data_start: u64,
    layout: u32,
    big_endian: bool,
    interleaved: bool,
    full_chunks: u64,
    /// Bytes of a last, partial chunk (npTDMS reads what of it the counts allow).
    partial: u64,
}

impl Segment {
    fn place(&self) -> String {
        place(self.ordinal, self.position)
    }
}

fn place(ordinal: usize, position: u64) -> String {
    format!("segment {ordinal} at byte {position}")
}

/// Where a listed channel's values come from.
#[derive(Debug)]
struct Plan {
    obj: u32,
    /// The `NI_Scale` chain, or why it cannot be applied.
    scaling: Result<Option<Scaling>, String>,
}

#[derive(Debug, Clone)]
enum Scale {
    /// Takes the DAQmx scaler with this id.
    Daqmx(u32),
    Linear {
        slope: f64,
        intercept: f64,
        input: u64,
    },
    Polynomial {
        coefficients: Vec<f64>,
        input: u64,
    },
    NoOp {
        input: u64,
    },
    Add {
        left: u64,
        right: u64,
    },
    Subtract {
        left: u64,
        right: u64,
    },
}

/// A channel's scale chain; the last scale gives the physical values.
#[derive(Debug, Clone)]
struct Scaling {
    scales: Vec<Scale>,
}

/// Where raw values come from for one gather over all segments.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Source {
    /// The channel's own data (a non-DAQmx channel, or a DAQmx one of a plain data type).
    Raw,
    /// The DAQmx scaler with this scale id.
    Scaler(u32),
}

/// Reads from a bounded window of the file in the segment's byte order. Every read checks the
/// window, so a lying length yields `None` instead of a panic or an oversized allocation.
struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
    end: usize,
    big_endian: bool,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: u64) -> Option<&'a [u8]> {
        let n = usize::try_from(n).ok()?;
        let stop = self.pos.checked_add(n)?;
        if stop > self.end {
            return None;
        }
        let out = self.bytes.get(self.pos..stop)?;
        self.pos = stop;
        Some(out)
    }

    fn array<const N: usize>(&mut self) -> Option<[u8; N]> {
        self.take(N as u64)?.first_chunk::<N>().copied()
    }

    fn u8(&mut self) -> Option<u8> {
        self.array::<1>().map(|a| a[0])
    }

    fn u32(&mut self) -> Option<u32> {
        let a = self.array::<4>()?;
        Some(if self.big_endian {
            u32::from_be_bytes(a)
        } else {
            u32::from_le_bytes(a)
        })
    }

    fn u64(&mut self) -> Option<u64> {
        let a = self.array::<8>()?;
        Some(if self.big_endian {
            u64::from_be_bytes(a)
        } else {
            u64::from_le_bytes(a)
        })
    }

    fn remaining(&self) -> u64 {
        self.end.saturating_sub(self.pos) as u64
    }

    /// A length-prefixed string, checked against the window before it is sliced.
    fn string(&mut self) -> Option<&'a [u8]> {
        let len = self.u32()?;
        self.take(u64::from(len))
    }

    fn value(&mut self, data_type: DataType) -> Option<Prop<'a>> {
        let big = self.big_endian;
        macro_rules! num {
            ($t:ty, $variant:ident, $as:ty) => {{
                let a = self.array::<{ size_of::<$t>() }>()?;
                let v = if big {
                    <$t>::from_be_bytes(a)
                } else {
                    <$t>::from_le_bytes(a)
                };
                Prop::$variant(v as $as)
            }};
        }
        Some(match data_type {
            DataType::I8 => num!(i8, Int, i64),
            DataType::I16 => num!(i16, Int, i64),
            DataType::I32 => num!(i32, Int, i64),
            DataType::I64 => num!(i64, Int, i64),
            DataType::U8 => num!(u8, Uint, u64),
            DataType::U16 => num!(u16, Uint, u64),
            DataType::U32 => num!(u32, Uint, u64),
            DataType::U64 => num!(u64, Uint, u64),
            DataType::F32 => num!(f32, Float, f64),
            DataType::F64 => num!(f64, Float, f64),
            DataType::String => Prop::Str(String::from_utf8_lossy(self.string()?)),
            DataType::Bool | DataType::Timestamp | DataType::ComplexF32 | DataType::ComplexF64 => {
                self.take(data_type.size()?)?;
                Prop::Other
            }
            DataType::Void | DataType::DaqmxRaw => return None,
        })
    }
}

/// Parses `/'group'/'channel'` (quotes inside names doubled).
fn parse_path(path: &str) -> Option<PathKind> {
    if path == "/" {
        return Some(PathKind::Root);
    }
    let mut parts = Vec::new();
    let mut rest = path;
    while !rest.is_empty() {
        rest = rest.strip_prefix("/'")?;
        let mut name = String::new();
        loop {
            let quote = rest.find('\'')?;
            name.push_str(&rest[..quote]);
            rest = &rest[quote + 1..];
            if let Some(after) = rest.strip_prefix('\'') {
                name.push('\'');
                rest = after;
            } else {
                break;
            }
        }
        parts.push(name);
        if parts.len() > 2 {
            return None;
        }
    }
    let mut parts = parts.into_iter();
    match (parts.next(), parts.next()) {
        (Some(group), None) => Some(PathKind::Group(group)),
        (Some(group), Some(channel)) => Some(PathKind::Channel(group, channel)),
        _ => None,
    }
}

/// Builds the index segment by segment.
struct Indexer<'a> {
    bytes: &'a [u8],
    objects: Vec<Object<'a>>,
    by_path: HashMap<&'a [u8], u32>,
    indexes: Vec<RawIndex>,
    layouts: Vec<Layout>,
    segments: Vec<Segment>,
    /// Per object, its entry as the most recent segment listed it (npTDMS's
    /// `_prev_segment_objects`): what a 0x00000000 index refers back to.
    previous: HashMap<u32, Entry>,
    budget: u64,
}

impl<'a> Indexer<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        Self {
            bytes,
            objects: Vec::new(),
            by_path: HashMap::new(),
            indexes: Vec::new(),
            layouts: Vec::new(),
            segments: Vec::new(),
            previous: HashMap::new(),
            budget: entry_budget(bytes.len()),
        }
    }

    fn spend(&mut self, entries: u64, at: &str) -> Result<(), FormatError> {
        self.budget = self.budget.checked_sub(entries).ok_or_else(|| {
            FormatError::at(
                at,
                "the object lists of this file's segments add up to far more entries than a \
                 file of its size can hold data for; it is not a TDMS file LabVIEW or DAQmx \
                 writes",
            )
        })?;
        Ok(())
    }

    fn run(mut self) -> Result<Tdms<'a>, FormatError> {
        let len = self.bytes.len() as u64;
        if !looks_like_tdms(self.bytes) {
            return Err(FormatError::at(
                "byte 0",
                "not a TDMS file: it does not start with the TDSm tag",
            ));
        }
        let mut position = 0u64;
        let mut ordinal = 0usize;
        let mut layout: Option<u32> = None;
        while position < len {
            let (next, new_layout) = self.segment(ordinal, position, layout)?;
            layout = new_layout;
            position = next;
            ordinal += 1;
        }
        self.finish()
    }

    /// Reads the segment at `position`; returns where the next one starts and the object list
    /// in force after it.
    fn segment(
        &mut self,
        ordinal: usize,
        position: u64,
        layout: Option<u32>,
    ) -> Result<(u64, Option<u32>), FormatError> {
        let at = place(ordinal, position);
        let file_len = self.bytes.len() as u64;
        let truncated = |what: String| {
            FormatError::at(
                at.clone(),
                format!(
                    "the file ends inside segment {ordinal} ({what}): the DAQ was stopped before \
                     it closed the file; re-export the file from the acquisition software or \
                     cut the recording back to its last complete segment"
                ),
            )
        };
        let start = usize::try_from(position).map_err(|_| truncated("offset".into()))?;
        let lead = self
            .bytes
            .get(start..)
            .and_then(|b| b.first_chunk::<28>())
            .ok_or_else(|| {
                truncated(format!(
                    "its 28-byte lead-in is cut off after {} bytes",
                    file_len - position
                ))
            })?;
        if &lead[..4] != TAG {
            return Err(FormatError::at(
                at,
                "the segment does not start with the TDSm tag: the previous segment's \
                 next-segment offset is wrong or the file is damaged",
            ));
        }
        let toc = u32::from_le_bytes([lead[4], lead[5], lead[6], lead[7]]);
        let big_endian = toc & TOC_BIG_ENDIAN != 0;
        let mut cur = Cursor {
            bytes: self.bytes,
            pos: start + 12,
            end: start + 28,
            big_endian,
        };
        let (next_offset, raw_offset) = match (cur.u64(), cur.u64()) {
            (Some(n), Some(r)) => (n, r),
            _ => return Err(truncated("lead-in".into())),
        };
        let body = position + LEAD_IN_LEN;
        let data_start = body
            .checked_add(raw_offset)
            .ok_or_else(|| FormatError::at(at.clone(), "raw data offset out of range"))?;
        let unknown_end = next_offset == OFFSET_UNKNOWN;
        let data_end = if unknown_end {
            file_len
        } else {
            let end = body
                .checked_add(next_offset)
                .ok_or_else(|| FormatError::at(at.clone(), "next-segment offset out of range"))?;
            if end > file_len {
                return Err(truncated(format!(
                    "it declares {} bytes after its lead-in, {} are present",
                    next_offset,
                    file_len - body
                )));
            }
            end
        };
        if data_start > data_end {
            if unknown_end {
                return Err(FormatError::at(
                    at,
                    format!(
                        "LabVIEW never closed segment {ordinal} (next-segment offset \
                         0xFFFFFFFFFFFFFFFF) and the file ends inside its metadata: the DAQ \
                         stopped while writing; re-export or cut the file back to its last \
                         complete segment"
                    ),
                ));
            }
            return Err(FormatError::at(
                at,
                format!(
                    "raw data offset {raw_offset} lies past the segment's end (next-segment \
                     offset {next_offset})"
                ),
            ));
        }

        let layout = if toc & TOC_META_DATA != 0 {
            let mut meta = Cursor {
                bytes: self.bytes,
                pos: usize::try_from(body).map_err(|_| truncated("offset".into()))?,
                end: usize::try_from(data_start).map_err(|_| truncated("offset".into()))?,
                big_endian,
            };
            Some(self.metadata(&at, &mut meta, toc, layout)?)
        } else {
            layout
        };

        let data_len = data_end - data_start;
        if data_len > 0 {
            let Some(layout_id) = layout else {
                return Err(FormatError::at(
                    at,
                    "the segment has raw data but no object list (no metadata here or before)",
                ));
            };
            self.place_data(
                ordinal,
                position,
                data_start,
                data_len,
                layout_id,
                toc,
                unknown_end,
            )?;
        }
        Ok((data_end, layout))
    }

    #[expect(
        clippy::too_many_arguments,
        reason = "one call site, all plain segment facts"
    )]
    fn place_data(
        &mut self,
        ordinal: usize,
        position: u64,
        data_start: u64,
        data_len: u64,
        layout_id: u32,
        toc: u32,
        unknown_end: bool,
    ) -> Result<(), FormatError> {
        let at = place(ordinal, position);
        let layout = self
            .layouts
            .get_mut(layout_id as usize)
            .ok_or_else(|| FormatError::at(at.clone(), "internal: layout missing"))?;
        if layout.chunk_bytes == 0 {
            return Err(FormatError::at(
                at,
                format!(
                    "the segment holds {data_len} bytes of raw data but its objects describe \
                     none"
                ),
            ));
        }
        let interleaved = toc & TOC_INTERLEAVED != 0 && !layout.daqmx;
        if interleaved && let Interleave::Impossible(why) = layout.interleave {
            return Err(FormatError::at(at, why));
        }
        let full_chunks = data_len / layout.chunk_bytes;
        let partial = data_len % layout.chunk_bytes;
        if unknown_end && partial != 0 {
            return Err(FormatError::at(
                at,
                format!(
                    "LabVIEW never closed segment {ordinal} (next-segment offset \
                     0xFFFFFFFFFFFFFFFF) and its {data_len} bytes of raw data up to the end \
                     of the file are not a whole number of {}-byte chunks: the last chunk was \
                     cut off when the DAQ stopped; re-export or cut the file back to its last \
                     complete segment",
                    layout.chunk_bytes
                ),
            ));
        }
        layout.full_chunks = layout.full_chunks.saturating_add(full_chunks);
        let segment = Segment {
            ordinal,
            position,
            data_start,
            layout: layout_id,
            big_endian: toc & TOC_BIG_ENDIAN != 0,
            interleaved: interleaved && layout.interleave != Interleave::Contiguous,
            full_chunks,
            partial,
        };
        if partial > 0 {
            // The partial chunk's counts differ per object; add them now (once per segment).
            let entries = layout.entries.len() as u64;
            self.spend(entries, &at)?;
            let layout = &self.layouts[layout_id as usize];
            for (i, entry) in layout.entries.iter().enumerate() {
                if !entry.has_data {
                    continue;
                }
                let n = partial_values(layout, &self.indexes, i, partial);
                let obj = &mut self.objects[entry.obj as usize];
                obj.len = obj.len.saturating_add(n);
            }
        }
        self.segments.push(segment);
        Ok(())
    }

    /// Reads a segment's metadata: its object list (new, or the previous one updated) and the
    /// objects' properties. Returns the layout in force.
    fn metadata(
        &mut self,
        at: &str,
        cur: &mut Cursor<'a>,
        toc: u32,
        previous_layout: Option<u32>,
    ) -> Result<u32, FormatError> {
        let short = || {
            FormatError::at(
                at,
                "the segment's metadata ends before what it announces (a length or count is \
                 larger than the bytes present)",
            )
        };
        let mut entries: Vec<Entry> = match previous_layout {
            Some(id) if toc & TOC_NEW_OBJ_LIST == 0 => {
                let carried = self.layouts[id as usize].entries.clone();
                self.spend(carried.len() as u64, at)?;
                carried
            }
            _ => Vec::new(),
        };
        let mut position_of: HashMap<u32, usize> = entries
            .iter()
            .enumerate()
            .map(|(i, e)| (e.obj, i))
            .collect();

        let count = cur.u32().ok_or_else(short)?;
        // An object takes at least 12 bytes (path length, index header, property count).
        if u64::from(count) > cur.remaining() / 12 {
            return Err(short());
        }
        for _ in 0..count {
            let path = cur.string().ok_or_else(short)?;
            let obj = self.object(at, path)?;
            let header = cur.u32().ok_or_else(short)?;
            let earlier = position_of
                .get(&obj)
                .map(|&i| entries[i])
                .or_else(|| self.previous.get(&obj).copied());
            let entry = match header {
                INDEX_NO_DATA => Entry {
                    obj,
                    index: earlier.map_or(NO_INDEX, |e| e.index),
                    has_data: false,
                },
                INDEX_SAME_AS_PREVIOUS => {
                    let index = earlier.map_or(NO_INDEX, |e| e.index);
                    if index == NO_INDEX {
                        return Err(FormatError::at(
                            at,
                            format!(
                                "object {} says its raw data index is the same as before, but \
                                 no earlier segment gave it one",
                                String::from_utf8_lossy(path)
                            ),
                        ));
                    }
                    Entry {
                        obj,
                        index,
                        has_data: true,
                    }
                }
                _ => {
                    let index = self.raw_index(at, cur, header, path)?;
                    Entry {
                        obj,
                        index,
                        has_data: true,
                    }
                }
            };
            if entry.index != NO_INDEX {
                let data_type = self.indexes[entry.index as usize].data_type();
                let object = &mut self.objects[obj as usize];
                match object.data_type {
                    None => object.data_type = Some(data_type),
                    Some(t) if t != data_type => {
                        return Err(FormatError::at(
                            at,
                            format!(
                                "channel {} changes its data type from {} to {}",
                                String::from_utf8_lossy(path),
                                t.name(),
                                data_type.name()
                            ),
                        ));
                    }
                    Some(_) => {}
                }
            }
            match position_of.get(&obj) {
                Some(&i) => entries[i] = entry,
                None => {
                    self.spend(1, at)?;
                    position_of.insert(obj, entries.len());
                    entries.push(entry);
                }
            }
            self.properties(at, cur, obj)?;
        }
        for entry in &entries {
            self.previous.insert(entry.obj, *entry);
        }
        // Segments that repeat their metadata unchanged share one layout.
        if let Some(id) = previous_layout
            && self.layouts[id as usize].entries == entries
        {
            return Ok(id);
        }
        let layout = self.layout(at, entries)?;
        let id = u32::try_from(self.layouts.len())
            .map_err(|_| FormatError::at(at, "too many object lists"))?;
        self.layouts.push(layout);
        Ok(id)
    }

    fn object(&mut self, at: &str, path: &'a [u8]) -> Result<u32, FormatError> {
        if let Some(&id) = self.by_path.get(path) {
            return Ok(id);
        }
        let text = std::str::from_utf8(path)
            .map_err(|_| FormatError::at(at, "an object path is not UTF-8 text"))?;
        let kind = parse_path(text).ok_or_else(|| {
            FormatError::at(
                at,
                format!("object path {text:?} is not /'group' or /'group'/'channel'"),
            )
        })?;
        let id = u32::try_from(self.objects.len())
            .map_err(|_| FormatError::at(at, "too many objects"))?;
        self.objects.push(Object {
            kind,
            props: HashMap::new(),
            data_type: None,
            len: 0,
        });
        self.by_path.insert(path, id);
        Ok(id)
    }

    fn raw_index(
        &mut self,
        at: &str,
        cur: &mut Cursor<'a>,
        header: u32,
        path: &[u8],
    ) -> Result<u32, FormatError> {
        let name = || String::from_utf8_lossy(path).into_owned();
        let short = || {
            FormatError::at(
                at,
                format!("the raw data index of {} ends before its end", name()),
            )
        };
        let bad = |msg: String| FormatError::at(at, format!("{}: {msg}", name()));
        let code = cur.u32().ok_or_else(short)?;
        let data_type = DataType::from_code(code)
            .ok_or_else(|| bad(format!("unknown data type 0x{code:08X}")))?;
        let dimension = cur.u32().ok_or_else(short)?;
        if dimension != 1 {
            return Err(bad(format!(
                "array dimension {dimension}; TDMS 2.0 allows only 1"
            )));
        }
        let values = cur.u64().ok_or_else(short)?;
        let index = match header {
            DAQMX_FORMAT_CHANGING | DAQMX_DIGITAL_LINE | DAQMX_DIGITAL_LINE_DOC => {
                let digital = header != DAQMX_FORMAT_CHANGING;
                let count = cur.u32().ok_or_else(short)?;
                let each = if digital { 17 } else { 20 };
                if u64::from(count) > cur.remaining() / each {
                    return Err(short());
                }
                let mut scalers = Vec::with_capacity(count as usize);
                for _ in 0..count {
                    let type_code = cur.u32().ok_or_else(short)?;
                    let buffer = cur.u32().ok_or_else(short)?;
                    let offset = cur.u32().ok_or_else(short)?;
                    let (byte_offset, bit) = if digital {
                        cur.u8().ok_or_else(short)?; // sample format bitmap
                        (u64::from(offset / 8), Some((offset % 8) as u8))
                    } else {
                        cur.u32().ok_or_else(short)?; // sample format bitmap
                        (u64::from(offset), None)
                    };
                    let scale_id = cur.u32().ok_or_else(short)?;
                    let scaler_type = DataType::from_daqmx_code(type_code)
                        .ok_or_else(|| bad(format!("unknown DAQmx scaler type {type_code}")))?;
                    scalers.push(Scaler {
                        data_type: scaler_type,
                        buffer,
                        byte_offset,
                        bit,
                        scale_id,
                    });
                }
                let count = cur.u32().ok_or_else(short)?;
                if u64::from(count) > cur.remaining() / 4 {
                    return Err(short());
                }
                let mut widths = Vec::with_capacity(count as usize);
                for _ in 0..count {
                    widths.push(u64::from(cur.u32().ok_or_else(short)?));
                }
                for s in &scalers {
                    let width = widths.get(s.buffer as usize).copied().ok_or_else(|| {
                        bad(format!(
                            "DAQmx scaler reads raw buffer {}, which it does not have",
                            s.buffer
                        ))
                    })?;
                    let size = s.data_type.size().unwrap_or(u64::MAX);
                    if s.byte_offset.saturating_add(size) > width {
                        return Err(bad(format!(
                            "DAQmx scaler at byte {} of {} bytes does not fit the {width}-byte \
                             raw buffer row",
                            s.byte_offset,
                            s.data_type.name()
                        )));
                    }
                    if s.bit.is_some()
                        && matches!(
                            s.data_type,
                            DataType::F32 | DataType::F64 | DataType::Timestamp
                        )
                    {
                        return Err(bad("a digital line scaler of a non-integer type".into()));
                    }
                }
                if scalers.is_empty() && values > 0 {
                    // Its values would be counted but sit nowhere in the raw buffers.
                    return Err(bad(format!(
                        "{values} DAQmx values but no scaler to read them"
                    )));
                }
                if data_type != DataType::DaqmxRaw {
                    // npTDMS: a DAQmx object of a plain type has exactly one scaler of it.
                    match scalers.as_slice() {
                        [s] if s.data_type == data_type => {}
                        _ => {
                            return Err(bad(format!(
                                "a DAQmx channel of type {} must have exactly one scaler of \
                                 that type",
                                data_type.name()
                            )));
                        }
                    }
                }
                RawIndex::Daqmx {
                    data_type,
                    values,
                    scalers,
                    widths,
                }
            }
            _ => {
                let bytes = match data_type {
                    DataType::String => {
                        let bytes = cur.u64().ok_or_else(short)?;
                        // The offsets alone take four bytes a value.
                        if values.checked_mul(4).is_none_or(|b| b > bytes) {
                            return Err(bad(format!(
                                "{values} strings cannot fit in {bytes} bytes"
                            )));
                        }
                        bytes
                    }
                    DataType::Void | DataType::DaqmxRaw if values != 0 => {
                        return Err(bad(format!("{values} values of type {}", data_type.name())));
                    }
                    DataType::Void | DataType::DaqmxRaw => 0,
                    t => values
                        .checked_mul(t.size().unwrap_or(0))
                        .ok_or_else(|| bad(format!("{values} values overflow the file size")))?,
                };
                RawIndex::Standard {
                    data_type,
                    values,
                    bytes,
                }
            }
        };
        let id = u32::try_from(self.indexes.len())
            .map_err(|_| FormatError::at(at, "too many raw data indexes"))?;
        self.indexes.push(index);
        Ok(id)
    }

    fn properties(&mut self, at: &str, cur: &mut Cursor<'a>, obj: u32) -> Result<(), FormatError> {
        let short =
            || FormatError::at(at, "the segment's properties end before what they announce");
        let count = cur.u32().ok_or_else(short)?;
        // A property takes at least 8 bytes (name length, type code).
        if u64::from(count) > cur.remaining() / 8 {
            return Err(short());
        }
        for _ in 0..count {
            let name = String::from_utf8_lossy(cur.string().ok_or_else(short)?);
            let code = cur.u32().ok_or_else(short)?;
            let data_type = DataType::from_code(code)
                .filter(|t| !matches!(t, DataType::Void | DataType::DaqmxRaw))
                .ok_or_else(|| {
                    FormatError::at(
                        at,
                        format!("property {name:?} has an unsupported data type 0x{code:08X}"),
                    )
                })?;
            let value = cur.value(data_type).ok_or_else(short)?;
            self.objects[obj as usize].props.insert(name, value);
        }
        Ok(())
    }

    /// Chunk geometry of an object list.
    fn layout(&self, at: &str, entries: Vec<Entry>) -> Result<Layout, FormatError> {
        let data: Vec<&RawIndex> = entries
            .iter()
            .filter(|e| e.has_data)
            .filter_map(|e| self.indexes.get(e.index as usize))
            .collect();
        let daqmx_count = data
            .iter()
            .filter(|i| matches!(i, RawIndex::Daqmx { .. }))
            .count();
        let overflow = || FormatError::at(at, "the segment's chunk size overflows");
        if daqmx_count > 0 {
            if daqmx_count != data.len() {
                return Err(FormatError::at(
                    at,
                    "the segment mixes DAQmx and non-DAQmx raw data",
                ));
            }
            // All DAQmx objects share the raw buffers; each buffer has as many rows as its
            // longest object (npTDMS `get_buffer_dimensions`).
            let mut widths: Option<&Vec<u64>> = None;
            let mut rows: Vec<u64> = Vec::new();
            for index in &data {
                if let RawIndex::Daqmx {
                    values,
                    scalers,
                    widths: w,
                    ..
                } = index
                {
                    match widths {
                        None => {
                            widths = Some(w);
                            rows = vec![0; w.len()];
                        }
                        Some(first) if first != w => {
                            return Err(FormatError::at(
                                at,
                                "DAQmx objects in one segment give different raw buffer widths",
                            ));
                        }
                        Some(_) => {}
                    }
                    for s in scalers {
                        if let Some(r) = rows.get_mut(s.buffer as usize) {
                            *r = (*r).max(*values);
                        }
                    }
                }
            }
            let buffers: Vec<(u64, u64)> = rows
                .iter()
                .zip(widths.map(|w| w.as_slice()).unwrap_or(&[]))
                .map(|(&r, &w)| (r, w))
                .collect();
            let mut chunk = 0u64;
            for &(r, w) in &buffers {
                chunk = r
                    .checked_mul(w)
                    .and_then(|b| chunk.checked_add(b))
                    .ok_or_else(overflow)?;
            }
            return Ok(Layout {
                entries,
                chunk_bytes: chunk,
                daqmx: true,
                buffers,
                interleave: Interleave::Impossible("DAQmx data"),
                full_chunks: 0,
            });
        }
        let mut chunk = 0u64;
        let mut row = 0u64;
        let mut counts = data.iter().map(|i| i.values());
        let first_count = counts.next();
        let same_count = counts.all(|c| Some(c) == first_count);
        let mut unsized_count = 0;
        for index in &data {
            if let RawIndex::Standard {
                data_type, bytes, ..
            } = index
            {
                chunk = chunk.checked_add(*bytes).ok_or_else(overflow)?;
                match data_type.size() {
                    Some(s) => row = row.checked_add(s).ok_or_else(overflow)?,
                    None => unsized_count += 1,
                }
            }
        }
        let interleave = if unsized_count == 0 {
            if same_count {
                Interleave::Rows(row)
            } else {
                Interleave::Impossible(
                    "interleaved data whose channels have different value counts",
                )
            }
        } else if unsized_count == 1 && data.len() == 1 {
            Interleave::Contiguous
        } else {
            Interleave::Impossible("interleaved data with string channels")
        };
        Ok(Layout {
            entries,
            chunk_bytes: chunk,
            daqmx: false,
            buffers: Vec::new(),
            interleave,
            full_chunks: 0,
        })
    }

    fn finish(mut self) -> Result<Tdms<'a>, FormatError> {
        for layout in &self.layouts {
            if layout.full_chunks == 0 {
                continue;
            }
            for entry in layout.entries.iter().filter(|e| e.has_data) {
                let values = self
                    .indexes
                    .get(entry.index as usize)
                    .map_or(0, RawIndex::values);
                let obj = &mut self.objects[entry.obj as usize];
                obj.len = obj
                    .len
                    .saturating_add(values.saturating_mul(layout.full_chunks));
            }
        }
        let mut channels = Vec::new();
        let mut plans = Vec::new();
        let groups: HashMap<&str, &HashMap<Cow<'a, str>, Prop<'a>>> = self
            .objects
            .iter()
            .filter_map(|o| match &o.kind {
                PathKind::Group(g) => Some((g.as_str(), &o.props)),
                _ => None,
            })
            .collect();
        let root = self.objects.iter().find(|o| o.kind == PathKind::Root);
        for (id, obj) in self.objects.iter().enumerate() {
            let PathKind::Channel(group, name) = &obj.kind else {
                continue;
            };
            if obj.len == 0 {
                continue;
            }
            // Every value of a channel has a row of its own (a byte at least; strings four for
            // their offsets), so a count beyond the file's size means the index is inconsistent;
            // checking it here bounds what `read` allocates.
            let len = usize::try_from(obj.len)
                .ok()
                .filter(|&n| n <= self.bytes.len())
                .ok_or_else(|| {
                    FormatError::at(
                        format!("channel {group}/{name}"),
                        format!(
                            "the index counts {} values, more than the file has bytes",
                            obj.len
                        ),
                    )
                })?;
            let text = |key: &str| obj.props.get(key).and_then(Prop::as_str);
            let unit = text("unit_string")
                .or_else(|| text("NI_UnitDescription"))
                .unwrap_or("")
                .to_string();
            let number = |key: &str| obj.props.get(key).and_then(Prop::as_f64);
            let time = match number("wf_increment") {
                Some(increment_s) => TimeBase::Uniform {
                    start_s: number("wf_start_offset").unwrap_or(0.0),
                    increment_s,
                },
                None => TimeBase::None,
            };
            channels.push(ChannelInfo {
                name: name.clone(),
                group: group.clone(),
                unit,
                len,
                time,
            });
            let levels = [
                Some(&obj.props),
                groups.get(group.as_str()).copied(),
                root.map(|r| &r.props),
            ];
            plans.push(Plan {
                obj: id as u32,
                scaling: channel_scaling(levels.into_iter().flatten()),
            });
        }
        Ok(Tdms {
            bytes: self.bytes,
            channels,
            plans,
            objects: self.objects,
            indexes: self.indexes,
            layouts: self.layouts,
            segments: self.segments,
        })
    }
}

/// Values object `entry` (position in the layout) has in a last chunk of `partial` bytes,
/// as npTDMS counts them: DAQmx buffers fill in order; other data in proportion (npTDMS's
/// rule for segments that are complete but not a whole number of chunks).
fn partial_values(layout: &Layout, indexes: &[RawIndex], entry: usize, partial: u64) -> u64 {
    let Some(index) = layout
        .entries
        .get(entry)
        .and_then(|e| indexes.get(e.index as usize))
    else {
        return 0;
    };
    match index {
        RawIndex::Daqmx { scalers, .. } => {
            let rows = partial_buffer_rows(layout, partial);
            let mut buffers = scalers.iter().map(|s| s.buffer);
            let Some(first) = buffers.next() else {
                return 0;
            };
            // npTDMS leaves channels whose scalers span buffers out of a partial chunk.
            if buffers.any(|b| b != first) {
                return 0;
            }
            rows.get(first as usize)
                .copied()
                .unwrap_or(0)
                .min(index.values())
        }
        RawIndex::Standard { values, .. } => {
            let n = u128::from(*values) * u128::from(partial) / u128::from(layout.chunk_bytes);
            n as u64
        }
    }
}

/// Rows of each DAQmx buffer present in a last chunk of `partial` bytes.
fn partial_buffer_rows(layout: &Layout, partial: u64) -> Vec<u64> {
    let mut left = partial;
    let mut rows = vec![0; layout.buffers.len()];
    for (i, &(r, w)) in layout.buffers.iter().enumerate() {
        let total = r.saturating_mul(w);
        if left > total {
            rows[i] = r;
            left -= total;
        } else {
            rows[i] = left / w.max(1);
            break;
        }
    }
    rows
}

/// The scale chain of a channel from the first of its own, its group's and the file's
/// properties that define one (npTDMS `scaling.get_scaling`).
fn channel_scaling<'p, 'a: 'p>(
    levels: impl Iterator<Item = &'p HashMap<Cow<'a, str>, Prop<'a>>>,
) -> Result<Option<Scaling>, String> {
    for props in levels {
        if let Some(s) = scaling_from(props)? {
            return Ok(Some(s));
        }
    }
    Ok(None)
}

fn scaling_from(props: &HashMap<Cow<'_, str>, Prop<'_>>) -> Result<Option<Scaling>, String> {
    let count = match props.get("NI_Number_Of_Scales") {
        Some(p) => p
            .as_u64()
            .ok_or("NI_Number_Of_Scales is not a whole number")?,
        None => {
            // npTDMS: one more than the highest NI_Scale[n]_Scale_Type present.
            let highest = props
                .keys()
                .filter_map(|k| {
                    k.strip_prefix("NI_Scale[")?
                        .strip_suffix("]_Scale_Type")?
                        .parse::<u64>()
                        .ok()
                })
                .max();
            match highest {
                Some(h) => h.saturating_add(1),
                None => return Ok(None),
            }
        }
    };
    if count == 0 {
        return Ok(None);
    }
    if props.get("NI_Scaling_Status").and_then(Prop::as_str) == Some("scaled") {
        // The values were written already scaled.
        return Ok(None);
    }
    if count > MAX_SCALES {
        return Err(format!("{count} scales in the channel's scale chain"));
    }
    let number = |key: String| -> Result<f64, String> {
        props
            .get(key.as_str())
            .and_then(Prop::as_f64)
            .ok_or_else(|| format!("property {key} is missing or not a number"))
    };
    let source = |key: String| -> Result<u64, String> {
        match props.get(key.as_str()) {
            None => Ok(RAW_INPUT_SOURCE),
            Some(p) => p
                .as_u64()
                .ok_or_else(|| format!("property {key} is not a scale index")),
        }
    };
    let mut scales = Vec::with_capacity(count as usize);
    for i in 0..count {
        let p = format!("NI_Scale[{i}]");
        let Some(kind) = props.get(format!("{p}_Scale_Type").as_str()) else {
            // Scales without a type are the DAQmx scalers themselves.
            let id = u32::try_from(i).map_err(|_| "scale index out of range")?;
            scales.push(Scale::Daqmx(id));
            continue;
        };
        let kind = kind.as_str().unwrap_or("");
        scales.push(match kind {
            "Linear" => Scale::Linear {
                slope: number(format!("{p}_Linear_Slope"))?,
                intercept: number(format!("{p}_Linear_Y_Intercept"))?,
                input: source(format!("{p}_Linear_Input_Source"))?,
            },
            "Polynomial" => {
                let n = match props.get(format!("{p}_Polynomial_Coefficients_Size").as_str()) {
                    Some(v) => v
                        .as_u64()
                        .ok_or("polynomial coefficient count is not a whole number")?,
                    None => 4,
                };
                if n > MAX_SCALES {
                    return Err(format!("{n} polynomial coefficients"));
                }
                let coefficients = (0..n)
                    .map(|k| number(format!("{p}_Polynomial_Coefficients[{k}]")))
                    .collect::<Result<_, _>>()?;
                Scale::Polynomial {
                    coefficients,
                    input: source(format!("{p}_Polynomial_Input_Source"))?,
                }
            }
            "AdvancedAPI" => Scale::NoOp {
                input: source(format!("{p}_AdvancedAPI_Input_Source"))?,
            },
            "Add" => Scale::Add {
                left: source(format!("{p}_Add_Left_Operand_Input_Source"))?,
                right: source(format!("{p}_Add_Right_Operand_Input_Source"))?,
            },
            "Subtract" => Scale::Subtract {
                left: source(format!("{p}_Subtract_Left_Operand_Input_Source"))?,
                right: source(format!("{p}_Subtract_Right_Operand_Input_Source"))?,
            },
            // npTDMS computes RTD, strain, table, thermistor and thermocouple scales and returns
            // raw data for unknown ones; rrlab refuses both rather than fit unscaled or
            // differently scaled values.
            other => {
                return Err(format!(
                    "scale {i} is of type {other:?}, which rrlab does not apply; export the \
                     channel scaled (NI_Scaling_Status = scaled) or as CSV"
                ));
            }
        });
    }
    Ok(Some(Scaling { scales }))
}

/// Where one object's values sit in the chunks of segments sharing a layout.
#[derive(Debug, Clone)]
struct Placement {
    index: u32,
    /// Contiguous data: bytes before this object in a whole chunk.
    offset: u64,
    /// Interleaved data: bytes before this object in a row.
    column: u64,
    /// DAQmx: bytes before each raw buffer in a whole chunk.
    buffer_starts: Vec<u64>,
}

impl Placement {
    fn of(layout: &Layout, indexes: &[RawIndex], obj: u32) -> Option<(usize, Self)> {
        let mut offset = 0u64;
        let mut column = 0u64;
        for (i, entry) in layout.entries.iter().enumerate() {
            if !entry.has_data {
                continue;
            }
            let index = indexes.get(entry.index as usize)?;
            if entry.obj == obj {
                let mut starts = Vec::with_capacity(layout.buffers.len());
                let mut at = 0u64;
                for &(r, w) in &layout.buffers {
                    starts.push(at);
                    at = at.saturating_add(r.saturating_mul(w));
                }
                return Some((
                    i,
                    Self {
                        index: entry.index,
                        offset,
                        column,
                        buffer_starts: starts,
                    },
                ));
            }
            if let RawIndex::Standard {
                data_type, bytes, ..
            } = index
            {
                offset = offset.saturating_add(*bytes);
                column = column.saturating_add(data_type.size().unwrap_or(0));
            }
        }
        None
    }
}

/// Decodes `count` values of `N` bytes spaced `stride` apart from the start of `src`, which the
/// caller has checked holds them.
#[inline]
fn decode<const N: usize>(
    src: &[u8],
    stride: usize,
    count: usize,
    out: &mut Vec<f64>,
    convert: impl Fn([u8; N]) -> f64,
) {
    if stride == N {
        let (values, _) = src.as_chunks::<N>();
        out.extend(values.iter().take(count).map(|v| convert(*v)));
    } else {
        // Whole strides first (exact-size, so `extend` reserves once and the loop has no
        // bounds checks), then the last value, which may end before a full stride.
        let whole = count.saturating_sub(1).min(src.len() / stride.max(1));
        out.extend(
            src.chunks_exact(stride)
                .take(whole)
                .map(|c| c.first_chunk::<N>().map_or(0.0, |v| convert(*v))),
        );
        if let Some(last) = src.get(whole * stride..).and_then(|c| c.first_chunk::<N>())
            && whole < count
        {
            out.push(convert(*last));
        }
    }
}

/// State carried across chunks while decoding one channel.
#[derive(Default)]
struct Decoder {
    /// First timestamp seen (seconds, 2^-64 fractions): timestamps are read as seconds after it.
    origin: Option<(i64, u64)>,
}

impl Decoder {
    /// Appends `count` values of `data_type` found every `stride` bytes from `start`.
    #[expect(
        clippy::too_many_arguments,
        reason = "a hot inner call with plain parameters"
    )]
    fn run(
        &mut self,
        bytes: &[u8],
        start: u64,
        stride: u64,
        count: u64,
        data_type: DataType,
        big: bool,
        bit: Option<u8>,
        out: &mut Vec<f64>,
    ) -> Result<(), String> {
        if count == 0 {
            return Ok(());
        }
        let size = data_type
            .size()
            .ok_or_else(|| format!("{} data cannot be read as numbers", data_type.name()))?;
        if matches!(data_type, DataType::ComplexF32 | DataType::ComplexF64) {
            return Err(format!(
                "{} data cannot be read as real numbers",
                data_type.name()
            ));
        }
        if stride < size {
            // Layouts never produce this (rows hold each value whole); refuse rather than
            // decode overlapping bytes.
            return Err("values overlap in the raw data layout".into());
        }
        let span = (count - 1)
            .checked_mul(stride)
            .and_then(|s| s.checked_add(size))
            .and_then(|s| s.checked_add(start));
        let src = span
            .and_then(|end| bytes.get(usize::try_from(start).ok()?..usize::try_from(end).ok()?))
            .ok_or("the channel's raw data runs past the end of its segment")?;
        let (stride, count) = (stride as usize, count as usize);
        let before = out.len();
        macro_rules! go {
            ($t:ty) => {{
                const N: usize = size_of::<$t>();
                match (big, bit) {
                    (false, None) => {
                        decode::<N>(src, stride, count, out, |a| <$t>::from_le_bytes(a) as f64)
                    }
                    (true, None) => {
                        decode::<N>(src, stride, count, out, |a| <$t>::from_be_bytes(a) as f64)
                    }
                    (false, Some(b)) => decode::<N>(src, stride, count, out, |a| {
                        ((<$t>::from_le_bytes(a) >> b) & 1) as f64
                    }),
                    (true, Some(b)) => decode::<N>(src, stride, count, out, |a| {
                        ((<$t>::from_be_bytes(a) >> b) & 1) as f64
                    }),
                }
            }};
        }
        match data_type {
            DataType::I8 => go!(i8),
            DataType::I16 => go!(i16),
            DataType::I32 => go!(i32),
            DataType::I64 => go!(i64),
            DataType::U8 => go!(u8),
            DataType::U16 => go!(u16),
            DataType::U32 => go!(u32),
            DataType::U64 => go!(u64),
            DataType::Bool => {
                decode::<1>(src, stride, count, out, |a| f64::from(u8::from(a[0] != 0)))
            }
            DataType::F32 if !big => decode::<4>(src, stride, count, out, |a| {
                f64::from(f32::from_le_bytes(a))
            }),
            DataType::F32 => decode::<4>(src, stride, count, out, |a| {
                f64::from(f32::from_be_bytes(a))
            }),
            DataType::F64 if !big => decode::<8>(src, stride, count, out, f64::from_le_bytes),
            DataType::F64 => decode::<8>(src, stride, count, out, f64::from_be_bytes),
            DataType::Timestamp => {
                for c in src.chunks(stride).take(count) {
                    let a = c.first_chunk::<16>().ok_or("timestamp cut off")?;
                    let (lo, hi) = a.split_at(8);
                    let (frac, secs) = if big {
                        (be_u64(hi), be_u64(lo) as i64)
                    } else {
                        (le_u64(lo), le_u64(hi) as i64)
                    };
                    let (s0, f0) = *self.origin.get_or_insert((secs, frac));
                    // Whole seconds and fractions are differenced apart, so sub-µs steps
                    // survive the 1904 epoch's ~3.8e9 s (and no hostile value overflows).
                    let whole = (i128::from(secs) - i128::from(s0)) as f64;
                    let frac = (i128::from(frac) - i128::from(f0)) as f64;
                    out.push(whole + frac / 18_446_744_073_709_551_616.0);
                }
            }
            _ => {
                return Err(format!(
                    "{} data cannot be read as numbers",
                    data_type.name()
                ));
            }
        }
        if out.len() - before != count {
            return Err("the channel's raw data runs past the end of its segment".into());
        }
        Ok(())
    }
}

fn le_u64(b: &[u8]) -> u64 {
    b.first_chunk::<8>().map_or(0, |a| u64::from_le_bytes(*a))
}

fn be_u64(b: &[u8]) -> u64 {
    b.first_chunk::<8>().map_or(0, |a| u64::from_be_bytes(*a))
}

impl Tdms<'_> {
    /// Every value of object `obj` from `source`, over all segments, unscaled.
    fn gather(&self, obj: u32, source: Source, len: usize) -> Result<Vec<f64>, FormatError> {
        // `len` was checked against the file size at open; cap anyway, growth stays correct.
        let mut out = Vec::with_capacity(len.min(self.bytes.len()));
        let mut decoder = Decoder::default();
        let mut cached: Option<(u32, Option<(usize, Placement)>)> = None;
        for seg in &self.segments {
            let layout = &self.layouts[seg.layout as usize];
            if cached.as_ref().is_none_or(|(id, _)| *id != seg.layout) {
                cached = Some((seg.layout, Placement::of(layout, &self.indexes, obj)));
            }
            let Some((_, Some((entry, placement)))) = &cached else {
                continue;
            };
            self.gather_segment(
                seg,
                layout,
                *entry,
                placement,
                source,
                &mut decoder,
                &mut out,
            )
            .map_err(|m| FormatError::at(seg.place(), m))?;
        }
        Ok(out)
    }

    #[expect(clippy::too_many_arguments, reason = "internal, called from one loop")]
    fn gather_segment(
        &self,
        seg: &Segment,
        layout: &Layout,
        entry: usize,
        placement: &Placement,
        source: Source,
        decoder: &mut Decoder,
        out: &mut Vec<f64>,
    ) -> Result<(), String> {
        let index = self
            .indexes
            .get(placement.index as usize)
            .ok_or("internal: raw data index missing")?;
        let chunks = seg.full_chunks + u64::from(seg.partial > 0);
        for chunk in 0..chunks {
            let base = seg.data_start + chunk * layout.chunk_bytes;
            let last_partial = chunk == seg.full_chunks;
            let values = if last_partial {
                partial_values(layout, &self.indexes, entry, seg.partial)
            } else {
                index.values()
            };
            match index {
                RawIndex::Standard { data_type, .. } => {
                    if source != Source::Raw {
                        return Err("the scale chain asks for a DAQmx scaler of a channel that \
                                    has no DAQmx data"
                            .into());
                    }
                    let size = data_type.size().unwrap_or(0);
                    let (start, stride) = if seg.interleaved {
                        let Interleave::Rows(row) = layout.interleave else {
                            return Err("interleaved data this layout cannot hold".into());
                        };
                        (base + placement.column, row)
                    } else if last_partial {
                        // In a partial chunk every object before this one is shortened too.
                        let mut offset = 0u64;
                        for (i, e) in layout.entries.iter().enumerate().take(entry) {
                            if !e.has_data {
                                continue;
                            }
                            let s = self
                                .indexes
                                .get(e.index as usize)
                                .and_then(|x| x.data_type().size())
                                .ok_or("cannot skip unsized data in a partial chunk")?;
                            offset += partial_values(layout, &self.indexes, i, seg.partial) * s;
                        }
                        (base + offset, size)
                    } else {
                        (base + placement.offset, size)
                    };
                    decoder.run(
                        self.bytes,
                        start,
                        stride,
                        values,
                        *data_type,
                        seg.big_endian,
                        None,
                        out,
                    )?;
                }
                RawIndex::Daqmx {
                    data_type, scalers, ..
                } => {
                    let scaler = match source {
                        Source::Raw if *data_type != DataType::DaqmxRaw => scalers.first(),
                        Source::Raw => {
                            return Err("DAQmx raw data needs its scale chain; the channel has \
                                        no NI_Scale properties"
                                .into());
                        }
                        Source::Scaler(id) => scalers.iter().find(|s| s.scale_id == id),
                    }
                    .ok_or("the scale chain names a DAQmx scaler this segment does not have")?;
                    let b = scaler.buffer as usize;
                    let &(_, width) = layout.buffers.get(b).ok_or("DAQmx buffer missing")?;
                    let buffer_start = if last_partial {
                        let rows = partial_buffer_rows(layout, seg.partial);
                        layout
                            .buffers
                            .iter()
                            .zip(rows)
                            .take(b)
                            .map(|(&(_, w), r)| r * w)
                            .sum::<u64>()
                    } else {
                        placement.buffer_starts.get(b).copied().unwrap_or(0)
                    };
                    decoder.run(
                        self.bytes,
                        base + buffer_start + scaler.byte_offset,
                        width,
                        values,
                        scaler.data_type,
                        seg.big_endian,
                        scaler.bit,
                        out,
                    )?;
                }
            }
        }
        Ok(())
    }

    /// Values of scale `scale` of the chain (or the raw data), computing its inputs first.
    fn evaluate(
        &self,
        obj: u32,
        scaling: &Scaling,
        scale: u64,
        depth: usize,
        len: usize,
        steps: &Cell<usize>,
    ) -> Result<Vec<f64>, String> {
        if depth > scaling.scales.len() {
            return Err("the channel's scale chain refers back to itself".into());
        }
        // Add and Subtract take two inputs; a chain of them that reuses inputs would otherwise
        // be evaluated exponentially often.
        steps.set(steps.get() + 1);
        if steps.get() > MAX_SCALE_STEPS {
            return Err("the channel's scale chain takes too many steps to evaluate".into());
        }
        let input = |i: u64| self.evaluate(obj, scaling, i, depth + 1, len, steps);
        if scale == RAW_INPUT_SOURCE {
            return self
                .gather(obj, Source::Raw, len)
                .map_err(|e| e.to_string());
        }
        let step = usize::try_from(scale)
            .ok()
            .and_then(|i| scaling.scales.get(i))
            .ok_or_else(|| {
                format!("the scale chain refers to scale {scale}, which is not defined")
            })?;
        Ok(match step {
            Scale::Daqmx(id) => self
                .gather(obj, Source::Scaler(*id), len)
                .map_err(|e| e.to_string())?,
            Scale::Linear {
                slope,
                intercept,
                input: i,
            } => {
                let mut v = input(*i)?;
                // Same operations as npTDMS (`data * slope + intercept`), so results agree
                // to the bit.
                v.iter_mut().for_each(|x| *x = *x * slope + intercept);
                v
            }
            Scale::Polynomial {
                coefficients,
                input: i,
            } => {
                let mut v = input(*i)?;
                match coefficients.split_last() {
                    None => v.iter_mut().for_each(|x| *x = 0.0),
                    // Horner from the highest coefficient, as numpy's polyval does.
                    Some((last, rest)) => v.iter_mut().for_each(|x| {
                        let mut acc = last + *x * 0.0;
                        for c in rest.iter().rev() {
                            acc = c + acc * *x;
                        }
                        *x = acc;
                    }),
                }
                v
            }
            Scale::NoOp { input: i } => input(*i)?,
            Scale::Add { left, right } => {
                let l = input(*left)?;
                let r = input(*right)?;
                l.iter().zip(&r).map(|(a, b)| a + b).collect()
            }
            Scale::Subtract { left, right } => {
                // npTDMS (and NI's Excel importer) subtract the left operand from the right.
                let l = input(*left)?;
                let r = input(*right)?;
                l.iter().zip(&r).map(|(a, b)| b - a).collect()
            }
        })
    }
}

impl Recording for Tdms<'_> {
    fn channels(&self) -> &[ChannelInfo] {
        &self.channels
    }

    fn read(&self, index: usize) -> Result<Vec<f64>, FormatError> {
        let (info, plan) = self
            .channels
            .get(index)
            .zip(self.plans.get(index))
            .ok_or_else(|| FormatError::at(format!("channel {index}"), "no such channel"))?;
        let channel = format!("channel {}/{}", info.group, info.name);
        let object = self
            .objects
            .get(plan.obj as usize)
            .ok_or_else(|| FormatError::at(&channel, "internal: object missing"))?;
        if let Some(t) = object.data_type
            && matches!(
                t,
                DataType::String | DataType::ComplexF32 | DataType::ComplexF64 | DataType::Void
            )
        {
            return Err(FormatError::at(
                channel,
                format!(
                    "a channel of {} data has no numeric values to fit",
                    t.name()
                ),
            ));
        }
        let values = match &plan.scaling {
            Err(why) => return Err(FormatError::at(channel, why.clone())),
            Ok(None) => self.gather(plan.obj, Source::Raw, info.len)?,
            Ok(Some(scaling)) => {
                let last = scaling.scales.len() as u64 - 1;
                self.evaluate(plan.obj, scaling, last, 0, info.len, &Cell::new(0))
                    .map_err(|m| FormatError::at(&channel, m))?
            }
        };
        if values.len() != info.len {
            return Err(FormatError::at(
                channel,
                format!(
                    "read {} values where the index counted {}",
                    values.len(),
                    info.len
                ),
            ));
        }
        Ok(values)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths() {
        assert_eq!(parse_path("/"), Some(PathKind::Root));
        assert_eq!(parse_path("/'G'"), Some(PathKind::Group("G".into())));
        assert_eq!(
            parse_path("/'G''s'/'a/b'"),
            Some(PathKind::Channel("G's".into(), "a/b".into()))
        );
        assert_eq!(parse_path("/'G"), None);
        assert_eq!(parse_path("/'a'/'b'/'c'"), None);
        assert_eq!(parse_path("x"), None);
    }

    #[test]
    fn not_tdms() {
        assert!(!looks_like_tdms(b"MDF "));
        let err = open(b"hello").err();
        assert_eq!(err.map(|e| e.place), Some("byte 0".to_string()));
    }
}
