//! A DAQ recording as the binary and text readers see it: named channels, each on its own
//! time base, decoded only when chosen.
//!
//! An MDF4 file may hold a 10 kHz group and a 10 Hz group, a TDMS file waveform channels with
//! their own start and increment. rrlab never resamples them onto a union time base: a chosen
//! channel keeps the time of its own group. Indexing a file reads only its metadata; the
//! samples of a channel are decoded when [`Recording::read`] asks for them, so a 200 MB file of
//! forty channels costs the memory of the two that are fitted.

use std::fmt;

/// Where a channel's sample times come from.
#[derive(Debug, Clone, PartialEq)]
pub enum TimeBase {
    /// The channel at this index of [`Recording::channels`] is this channel's master (its
    /// group's time channel); both have the same number of samples.
    Master(usize),
    /// Evenly spaced samples: sample `i` is at `start_s + i·increment_s` (a TDMS waveform's
    /// `wf_start_offset`/`wf_increment`, an MDF virtual master).
    Uniform {
        /// Time of the first sample, s.
        start_s: f64,
        /// Sample interval, s.
        increment_s: f64,
    },
    /// This channel is itself a master (time) channel.
    IsMaster,
    /// The file gives no time for this channel; an upload must name a time channel of the
    /// same length explicitly.
    None,
}

/// One channel of a recording: its metadata, not its samples.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelInfo {
    /// The channel's name as the file writes it.
    pub name: String,
    /// The group it belongs to (an MDF channel group's acquisition name or `CG<n>`, a TDMS
    /// group's name, `data` for a VBO file).
    pub group: String,
    /// Its unit as the file writes it (`km/h`, `s`, `rad`), empty when the file gives none.
    pub unit: String,
    /// Number of samples.
    pub len: usize,
    /// Where its sample times come from.
    pub time: TimeBase,
}

/// A problem reading a file, with the place in the file it was found at.
#[derive(Debug, Clone, PartialEq)]
pub struct FormatError {
    /// Where: `block CN at byte 0x1a40`, `segment 3 at byte 4096`, `line 17`.
    pub place: String,
    /// What is wrong and, where it helps, what to do.
    pub message: String,
}

impl FormatError {
    /// A problem at `place`.
    pub fn at(place: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            place: place.into(),
            message: message.into(),
        }
    }
}

impl fmt::Display for FormatError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.place, self.message)
    }
}

impl std::error::Error for FormatError {}

/// A parsed file: the channel index, and a reader that decodes one channel's physical values
/// (after the file's own conversions and scaling) on demand.
pub trait Recording {
    /// Every channel the file holds, masters included, in file order.
    fn channels(&self) -> &[ChannelInfo];

    /// The physical values of channel `index` (of [`Recording::channels`]), after the file's
    /// conversion (MDF CC block, TDMS DAQmx scaling). Master channels are read in seconds
    /// relative to the file's own time origin.
    fn read(&self, index: usize) -> Result<Vec<f64>, FormatError>;

    /// The sample times of channel `index` in s, from its [`TimeBase`]; `None` when the file
    /// gives it no time.
    fn times(&self, index: usize) -> Option<Result<Vec<f64>, FormatError>> {
        let info = self.channels().get(index)?;
        match &info.time {
            TimeBase::Master(master) => Some(self.read(*master)),
            TimeBase::IsMaster => Some(self.read(index)),
            TimeBase::Uniform {
                start_s,
                increment_s,
            } => Some(Ok((0..info.len)
                .map(|i| start_s + i as f64 * increment_s)
                .collect())),
            TimeBase::None => None,
        }
    }
}
