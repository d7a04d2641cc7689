//! TensorBoard event files, written directly: a TFRecord stream of `Event` protocol buffers
//! holding scalar summaries. Only the few protobuf fields TensorBoard reads for scalars are
//! encoded (wall_time, step, file_version, summary.value{tag, simple_value}), so no protobuf
//! library is needed.
//!
//! TFRecord framing: `u64 length (LE) · u32 masked CRC-32C of the length · data · u32 masked
//! CRC-32C of the data`, with mask(c) = ((c >> 15) | (c << 17)) + 0xa282ead8.

use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};

/// CRC-32C (Castagnoli), bitwise-reflected polynomial 0x82F63B78.
pub fn crc32c(data: &[u8]) -> u32 {
    static TABLE: std::sync::OnceLock<[u32; 256]> = std::sync::OnceLock::new();
    let table = TABLE.get_or_init(|| {
        let mut t = [0u32; 256];
        for (i, e) in t.iter_mut().enumerate() {
            let mut c = i as u32;
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0x82F6_3B78 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
            *e = c;
        }
        t
    });
    let mut c = !0u32;
    for b in data {
        c = table[((c ^ *b as u32) & 0xff) as usize] ^ (c >> 8);
    }
    !c
}

fn masked_crc(data: &[u8]) -> u32 {
    let c = crc32c(data);
    (c.rotate_right(15)).wrapping_add(0xa282_ead8)
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn bytes_field(out: &mut Vec<u8>, field: u32, data: &[u8]) {
    varint(out, ((field << 3) | 2) as u64);
    varint(out, data.len() as u64);
    out.extend_from_slice(data);
}

fn event(wall_time: f64, step: i64) -> Vec<u8> {
    let mut e = Vec::new();
    e.push(0x09); // field 1, 64-bit: wall_time
    e.extend_from_slice(&wall_time.to_le_bytes());
    e.push(0x10); // field 2, varint: step
    varint(&mut e, step as u64);
    e
}

/// Writes scalars to one `events.out.tfevents.*` file.
pub struct EventWriter {
    path: PathBuf,
    out: BufWriter<File>,
}

impl EventWriter {
    /// Creates a new event file in folder `dir` (created if needed).
    pub fn create(dir: &Path) -> std::io::Result<EventWriter> {
        std::fs::create_dir_all(dir)?;
        let now = wall_time();
        let path = dir.join(format!(
            "events.out.tfevents.{}.corvid.{}",
            now as u64,
            std::process::id()
        ));
        let mut w = EventWriter {
            out: BufWriter::new(File::create(&path)?),
            path,
        };
        let mut e = event(now, 0);
        bytes_field(&mut e, 3, b"brain.Event:2");
        w.record(&e)?;
        Ok(w)
    }

    /// The file written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn record(&mut self, data: &[u8]) -> std::io::Result<()> {
        let len = (data.len() as u64).to_le_bytes();
        self.out.write_all(&len)?;
        self.out.write_all(&masked_crc(&len).to_le_bytes())?;
        self.out.write_all(data)?;
        self.out.write_all(&masked_crc(data).to_le_bytes())
    }

    /// One event holding the scalars `(tag, value)` at `step`.
    pub fn scalars(&mut self, step: i64, values: &[(&str, f32)]) -> std::io::Result<()> {
        let mut summary = Vec::new();
        for (tag, v) in values {
            let mut value = Vec::new();
            bytes_field(&mut value, 1, tag.as_bytes());
            value.push(0x15); // field 2, 32-bit: simple_value
            value.extend_from_slice(&v.to_le_bytes());
            bytes_field(&mut summary, 1, &value);
        }
        let mut e = event(wall_time(), step);
        bytes_field(&mut e, 5, &summary);
        self.record(&e)
    }

    /// Flushes to the file.
    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

fn wall_time() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// A scalar read back from an event file: (step, tag, value).
pub type Scalar = (i64, String, f32);

fn read_varint(b: &[u8], i: &mut usize) -> Option<u64> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let byte = *b.get(*i)?;
        *i += 1;
        v |= ((byte & 0x7f) as u64) << shift;
        if byte & 0x80 == 0 {
            return Some(v);
        }
    }
    None
}

/// Fields of one protobuf message: (field number, wire type, varint value or bytes).
fn fields(b: &[u8]) -> Option<Vec<(u32, u64, &[u8])>> {
    let mut i = 0;
    let mut out = Vec::new();
    while i < b.len() {
        let key = read_varint(b, &mut i)?;
        let (field, wire) = ((key >> 3) as u32, key & 7);
        match wire {
            0 => out.push((field, read_varint(b, &mut i)?, &b[i..i])),
            1 => {
                out.push((field, 0, b.get(i..i + 8)?));
                i += 8;
            }
            2 => {
                let n = read_varint(b, &mut i)? as usize;
                out.push((field, 0, b.get(i..i + n)?));
                i += n;
            }
            5 => {
                out.push((field, 0, b.get(i..i + 4)?));
                i += 4;
            }
            _ => return None,
        }
    }
    Some(out)
}

/// Reads every scalar of an event file, checking both CRCs of every record (for tests and
/// `corvid plot`). An error names the byte offset of the first bad record.
pub fn read_scalars(path: &Path) -> Result<Vec<Scalar>, String> {
    let mut bytes = Vec::new();
    File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let mut out = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        let bad = |what: &str| format!("{}: {what} in the record at byte {i}", path.display());
        let len_b = bytes.get(i..i + 8).ok_or_else(|| bad("truncated length"))?;
        let n = u64::from_le_bytes(len_b.try_into().expect("8 bytes")) as usize;
        let crc = bytes.get(i + 8..i + 12).ok_or_else(|| bad("truncated"))?;
        if u32::from_le_bytes(crc.try_into().expect("4 bytes")) != masked_crc(len_b) {
            return Err(bad("bad length CRC"));
        }
        let data = bytes
            .get(i + 12..i + 12 + n)
            .ok_or_else(|| bad("truncated data"))?;
        let crc = bytes
            .get(i + 12 + n..i + 16 + n)
            .ok_or_else(|| bad("truncated"))?;
        if u32::from_le_bytes(crc.try_into().expect("4 bytes")) != masked_crc(data) {
            return Err(bad("bad data CRC"));
        }
        let ev = fields(data).ok_or_else(|| bad("bad protobuf"))?;
        let step = ev
            .iter()
            .find(|f| f.0 == 2)
            .map(|f| f.1 as i64)
            .unwrap_or(0);
        for (_, _, summary) in ev.iter().filter(|f| f.0 == 5) {
            for (_, _, value) in fields(summary).ok_or_else(|| bad("bad summary"))? {
                let vf = fields(value).ok_or_else(|| bad("bad value"))?;
                let tag = vf.iter().find(|f| f.0 == 1).map(|f| f.2).unwrap_or(&[]);
                if let Some(v) = vf.iter().find(|f| f.0 == 2) {
                    let v = f32::from_le_bytes(v.2.try_into().map_err(|_| bad("bad float"))?);
                    out.push((step, String::from_utf8_lossy(tag).into_owned(), v));
                }
            }
        }
        i += 16 + n;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_the_standard_check_value() {
        // The CRC catalogue's check value for CRC-32C.
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(b""), 0);
    }

    #[test]
    fn scalars_round_trip_and_damage_is_detected() {
        let dir = std::env::temp_dir().join(format!("corvid-tb-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut w = EventWriter::create(&dir).unwrap();
        w.scalars(1, &[("mean_episode_reward", 58.5), ("entropy", -1.25)])
            .unwrap();
        w.scalars(300, &[("mean_episode_reward", f32::NAN)])
            .unwrap();
        w.flush().unwrap();
        let path = w.path().to_path_buf();
        let got = read_scalars(&path).unwrap();
        assert_eq!(got.len(), 3);
        assert_eq!(got[0], (1, "mean_episode_reward".into(), 58.5));
        assert_eq!(got[1], (1, "entropy".into(), -1.25));
        assert_eq!((got[2].0, got[2].2.is_nan()), (300, true));
        let mut bytes = std::fs::read(&path).unwrap();
        let k = bytes.len() - 6;
        bytes[k] ^= 1;
        std::fs::write(&path, &bytes).unwrap();
        assert!(read_scalars(&path).unwrap_err().contains("CRC"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
