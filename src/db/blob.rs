//! Writing large blobs without copying them.
//!
//! Binding a 25 MB upload as a parameter costs two full copies (sqlx owns its arguments, and
//! SQLite copies a transient binding), which alone would put a million-row upload past the
//! memory budget of 4× its size. Instead the row is inserted with `zeroblob(n)` and filled with
//! SQLite's incremental blob I/O, straight from the buffers we already hold.

use std::ffi::{CStr, c_int};
use std::ptr::NonNull;

use libsqlite3_sys as ffi;
use sqlx::SqliteConnection;

/// Fills the zeroblob in `table.column` of row `rowid` with `chunks`, in order. The blob must
/// have been created with exactly the total length of the chunks.
pub async fn fill(
    conn: &mut SqliteConnection,
    table: &CStr,
    column: &CStr,
    rowid: i64,
    chunks: impl Iterator<Item = impl AsRef<[u8]>>,
) -> Result<(), sqlx::Error> {
    let mut handle = conn.lock_handle().await?;
    let db: NonNull<ffi::sqlite3> = handle.as_raw_handle();
    let mut blob: *mut ffi::sqlite3_blob = std::ptr::null_mut();
    // SAFETY: `db` is a live connection held exclusively through `handle` for this whole
    // function; the strings are NUL-terminated; `blob` is written by SQLite on success.
    let rc = unsafe {
        ffi::sqlite3_blob_open(
            db.as_ptr(),
            c"main".as_ptr(),
            table.as_ptr(),
            column.as_ptr(),
            rowid,
            1,
            &mut blob,
        )
    };
    check(db, rc)?;
    let mut offset: c_int = 0;
    let mut result = Ok(());
    for chunk in chunks {
        let chunk = chunk.as_ref();
        let Ok(len) = c_int::try_from(chunk.len()) else {
            result = Err(sqlx::Error::Protocol("blob chunk larger than 2 GiB".into()));
            break;
        };
        // SAFETY: `blob` is open; `chunk` is a valid buffer of `len` bytes for the call.
        let rc = unsafe { ffi::sqlite3_blob_write(blob, chunk.as_ptr().cast(), len, offset) };
        if let Err(err) = check(db, rc) {
            result = Err(err);
            break;
        }
        offset += len;
    }
    // SAFETY: `blob` was opened above and is closed exactly once.
    let rc = unsafe { ffi::sqlite3_blob_close(blob) };
    result.and(check(db, rc))
}

fn check(db: NonNull<ffi::sqlite3>, rc: c_int) -> Result<(), sqlx::Error> {
    if rc == ffi::SQLITE_OK {
        return Ok(());
    }
    // SAFETY: `db` is live; sqlite3_errmsg returns a NUL-terminated string owned by SQLite.
    let message = unsafe { CStr::from_ptr(ffi::sqlite3_errmsg(db.as_ptr())) }
        .to_string_lossy()
        .into_owned();
    Err(sqlx::Error::Protocol(format!(
        "sqlite blob I/O failed ({rc}): {message}"
    )))
}
