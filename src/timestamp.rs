//! Instants in UTC, as rrlab stores and shows them: `YYYY-MM-DDTHH:MM:SS.fffZ`, to the
//! millisecond, a form that sorts as text in time order (so SQLite compares them as text).
//! Parsing and calendar arithmetic are jiff's.

use std::fmt;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// The stored text form.
const STORED: &str = "%Y-%m-%dT%H:%M:%S%.3fZ";

/// An instant, to the millisecond.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Timestamp(jiff::Timestamp);

impl Timestamp {
    /// Now.
    pub fn now() -> Self {
        Self::from_jiff(jiff::Timestamp::now())
    }

    /// A time to the millisecond, as stored.
    pub fn from_jiff(t: jiff::Timestamp) -> Self {
        // Stored to the millisecond: drop the rest so a value reads back equal to itself.
        Self(jiff::Timestamp::from_millisecond(t.as_millisecond()).unwrap_or(t))
    }

    /// Reads a date (`2026-12-01`, midnight UTC) or an RFC 3339 time (`2026-12-01T10:30Z`,
    /// `2026-12-01T10:30:05.5+01:00`, converted to UTC). `None` for anything else, an
    /// impossible date (`2026-02-31`) included.
    pub fn parse(text: &str) -> Option<Self> {
        let text = text.trim();
        if let Ok(t) = text.parse::<jiff::Timestamp>() {
            return Some(Self::from_jiff(t));
        }
        if text.len() != 10 {
            return None;
        }
        let date = text.parse::<jiff::civil::Date>().ok()?;
        date.to_zoned(jiff::tz::TimeZone::UTC)
            .ok()
            .map(|z| Self::from_jiff(z.timestamp()))
    }

    /// As [`Timestamp::parse`], but a bare date means the last millisecond of that day: the
    /// upper bound of a range "to 2026-12-01" includes that day.
    pub fn parse_end_of_day(text: &str) -> Option<Self> {
        let start = Self::parse(text)?;
        if text.trim().len() != 10 {
            return Some(start);
        }
        let next_day = start
            .0
            .checked_add(jiff::SignedDuration::from_hours(24))
            .ok()?;
        next_day
            .checked_sub(jiff::SignedDuration::from_millis(1))
            .ok()
            .map(Self)
    }

    /// Seconds since 1970-01-01T00:00:00Z (negative before).
    pub fn unix_seconds(self) -> f64 {
        self.0.as_millisecond() as f64 / 1000.0
    }

    /// The instant `unix_seconds` after 1970-01-01T00:00:00Z; `None` outside jiff's range.
    pub fn from_unix_seconds(unix_seconds: f64) -> Option<Self> {
        if !unix_seconds.is_finite() {
            return None;
        }
        jiff::Timestamp::from_millisecond((unix_seconds * 1000.0).floor() as i64)
            .ok()
            .map(Self)
    }

    /// This instant moved by `seconds` (earlier when negative), saturating at jiff's range.
    pub fn plus_seconds(self, seconds: i64) -> Self {
        let moved = self
            .0
            .checked_add(jiff::SignedDuration::from_secs(seconds))
            .unwrap_or(if seconds < 0 {
                jiff::Timestamp::MIN
            } else {
                jiff::Timestamp::MAX
            });
        Self::from_jiff(moved)
    }

    /// jiff's value, for calendar arithmetic.
    pub fn as_jiff(self) -> jiff::Timestamp {
        self.0
    }
}

impl fmt::Display for Timestamp {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0.strftime(STORED))
    }
}

impl Serialize for Timestamp {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for Timestamp {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let text = String::deserialize(deserializer)?;
        Self::parse(&text).ok_or_else(|| {
            serde::de::Error::custom(format!(
                "'{text}' is not a time: write e.g. 2026-12-01T10:30:00Z or 2026-12-01"
            ))
        })
    }
}

impl utoipa::PartialSchema for Timestamp {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{KnownFormat, ObjectBuilder, SchemaFormat, Type};
        ObjectBuilder::new()
            .schema_type(Type::String)
            .format(Some(SchemaFormat::KnownFormat(KnownFormat::DateTime)))
            .description(Some("UTC, `YYYY-MM-DDTHH:MM:SS.fffZ`"))
            .into()
    }
}

impl utoipa::ToSchema for Timestamp {}

impl sqlx::Type<sqlx::Sqlite> for Timestamp {
    fn type_info() -> sqlx::sqlite::SqliteTypeInfo {
        <String as sqlx::Type<sqlx::Sqlite>>::type_info()
    }

    fn compatible(ty: &sqlx::sqlite::SqliteTypeInfo) -> bool {
        <String as sqlx::Type<sqlx::Sqlite>>::compatible(ty)
    }
}

impl<'r> sqlx::Decode<'r, sqlx::Sqlite> for Timestamp {
    fn decode(value: sqlx::sqlite::SqliteValueRef<'r>) -> Result<Self, sqlx::error::BoxDynError> {
        let text = <&str as sqlx::Decode<sqlx::Sqlite>>::decode(value)?;
        Self::parse(text).ok_or_else(|| format!("stored time '{text}' does not parse").into())
    }
}

impl<'q> sqlx::Encode<'q, sqlx::Sqlite> for Timestamp {
    fn encode_by_ref(
        &self,
        buf: &mut <sqlx::Sqlite as sqlx::Database>::ArgumentBuffer,
    ) -> Result<sqlx::encode::IsNull, sqlx::error::BoxDynError> {
        <String as sqlx::Encode<sqlx::Sqlite>>::encode(self.to_string(), buf)
    }
}

/// Microseconds from 1970-01-01 to PostgreSQL's epoch, 2000-01-01T00:00:00Z.
const PG_EPOCH_UNIX_MICROS: i64 = 946_684_800_000_000;

/// PostgreSQL's `timestamptz` (type oid 1184): in the binary protocol, microseconds since
/// 2000-01-01 UTC as a big-endian i64.
impl sqlx::Type<sqlx::Postgres> for Timestamp {
    fn type_info() -> sqlx::postgres::PgTypeInfo {
        sqlx::postgres::PgTypeInfo::with_oid(sqlx::postgres::types::Oid(1184))
    }
}

impl<'r> sqlx::Decode<'r, sqlx::Postgres> for Timestamp {
    fn decode(value: sqlx::postgres::PgValueRef<'r>) -> Result<Self, sqlx::error::BoxDynError> {
        match value.format() {
            sqlx::postgres::PgValueFormat::Binary => {
                let micros = <i64 as sqlx::Decode<sqlx::Postgres>>::decode(value)?;
                let unix = micros
                    .checked_add(PG_EPOCH_UNIX_MICROS)
                    .ok_or("timestamptz out of range")?;
                Ok(Self::from_jiff(jiff::Timestamp::from_microsecond(unix)?))
            }
            // The text form (`2026-12-01 10:30:00.5+00`) only comes from simple queries.
            sqlx::postgres::PgValueFormat::Text => {
                let text = value.as_str()?;
                let iso = text.replacen(' ', "T", 1);
                let iso = match iso.rfind(['+', '-']) {
                    // A bare `+00` offset: jiff wants `+00:00`.
                    Some(at) if at > 10 && iso[at..].len() == 3 => format!("{iso}:00"),
                    _ => iso,
                };
                Self::parse(&iso)
                    .ok_or_else(|| format!("stored time '{text}' does not parse").into())
            }
        }
    }
}

impl<'q> sqlx::Encode<'q, sqlx::Postgres> for Timestamp {
    fn encode_by_ref(
        &self,
        buf: &mut sqlx::postgres::PgArgumentBuffer,
    ) -> Result<sqlx::encode::IsNull, sqlx::error::BoxDynError> {
        let micros = self
            .0
            .as_microsecond()
            .checked_sub(PG_EPOCH_UNIX_MICROS)
            .ok_or("time out of timestamptz's range")?;
        <i64 as sqlx::Encode<sqlx::Postgres>>::encode(micros, buf)
    }

    fn size_hint(&self) -> usize {
        8
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stored(text: &str) -> Option<String> {
        Timestamp::parse(text).map(|t| t.to_string())
    }

    #[test]
    fn times_are_read_into_sortable_utc() {
        assert_eq!(
            stored("2026-12-01").as_deref(),
            Some("2026-12-01T00:00:00.000Z")
        );
        assert_eq!(
            stored("2026-12-01T10:30Z").as_deref(),
            Some("2026-12-01T10:30:00.000Z")
        );
        assert_eq!(
            stored("2026-12-01T10:30:05.5Z").as_deref(),
            Some("2026-12-01T10:30:05.500Z")
        );
        assert_eq!(
            stored("2026-12-01T10:30:00+02:00").as_deref(),
            Some("2026-12-01T08:30:00.000Z"),
            "an offset is converted, not refused"
        );
        for bad in [
            "2026-13-01",
            "2026-02-31",
            "yesterday",
            "2026-12-01T25:00Z",
            "",
        ] {
            assert_eq!(stored(bad), None, "{bad}");
        }
    }

    #[test]
    fn a_bare_date_as_an_upper_bound_takes_the_whole_day() {
        let end = Timestamp::parse_end_of_day("2024-02-28").map(|t| t.to_string());
        assert_eq!(end.as_deref(), Some("2024-02-28T23:59:59.999Z"));
        let exact = Timestamp::parse_end_of_day("2024-02-28T12:00Z").map(|t| t.to_string());
        assert_eq!(exact.as_deref(), Some("2024-02-28T12:00:00.000Z"));
    }

    #[test]
    fn text_order_is_time_order_and_round_trips() {
        let a = Timestamp::parse("1969-12-31T23:59:59.999Z").unwrap();
        let b = Timestamp::parse("2000-02-29T00:00:00Z").unwrap();
        assert!(a < b && a.to_string() < b.to_string());
        assert!((a.unix_seconds() + 0.001).abs() < 1e-9);
        assert_eq!(Timestamp::from_unix_seconds(b.unix_seconds()), Some(b));
        assert_eq!(Timestamp::parse(&b.to_string()), Some(b));
    }
}
