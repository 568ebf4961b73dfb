//! A reader of OMG CDR (XCDR1, plain, final types), the serialisation of ROS 2 messages: a
//! 4-byte encapsulation header (`00 00` big-endian or `00 01` little-endian, two option bytes),
//! then each field in order, primitives aligned to their own size counted from the end of the
//! header, strings and sequences as a `u32` length and their elements. Every read is bounded
//! by the buffer: a length beyond the bytes left is an error, never an allocation.

/// A CDR decoding failure: what was being read, at which byte of the message.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CdrError {
    pub offset: usize,
    pub what: String,
}

impl std::fmt::Display for CdrError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "CDR byte {}: {}", self.offset, self.what)
    }
}

pub type CdrResult<T> = std::result::Result<T, CdrError>;

/// A cursor over one CDR-encoded message.
#[derive(Debug)]
pub struct CdrReader<'a> {
    data: &'a [u8],
    /// Position in `data`; alignment is counted from [`HEADER_LEN`].
    pos: usize,
    little_endian: bool,
}

/// The encapsulation header's length.
pub const HEADER_LEN: usize = 4;

impl<'a> CdrReader<'a> {
    /// A reader of `data`, a whole message with its encapsulation header.
    pub fn new(data: &'a [u8]) -> CdrResult<Self> {
        if data.len() < HEADER_LEN {
            return Err(CdrError {
                offset: 0,
                what: format!("{} bytes, shorter than the 4-byte encapsulation header", data.len()),
            });
        }
        let little_endian = match (data[0], data[1]) {
            (0, 0) => false,
            (0, 1) => true,
            (a, b) => {
                return Err(CdrError {
                    offset: 0,
                    what: format!(
                        "encapsulation {a:02x} {b:02x} is not plain CDR (00 00 or 00 01)"
                    ),
                })
            }
        };
        Ok(Self { data, pos: HEADER_LEN, little_endian })
    }

    pub fn little_endian(&self) -> bool {
        self.little_endian
    }

    /// The byte position in the message (header included).
    pub fn position(&self) -> usize {
        self.pos
    }

    fn error<T>(&self, what: impl Into<String>) -> CdrResult<T> {
        Err(CdrError { offset: self.pos, what: what.into() })
    }

    fn align(&mut self, n: usize) -> CdrResult<()> {
        let rel = self.pos - HEADER_LEN;
        let pad = (n - rel % n) % n;
        if self.data.len() - self.pos < pad {
            return self.error("message ends inside alignment padding");
        }
        self.pos += pad;
        Ok(())
    }

    fn take(&mut self, n: usize, what: &str) -> CdrResult<&'a [u8]> {
        if self.data.len() - self.pos < n {
            return self
                .error(format!("{what}: needs {n} bytes, {} left", self.data.len() - self.pos));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, what: &str) -> CdrResult<[u8; N]> {
        self.align(N)?;
        let mut b = [0u8; N];
        b.copy_from_slice(self.take(N, what)?);
        Ok(b)
    }

    pub fn u8(&mut self, what: &str) -> CdrResult<u8> {
        Ok(self.take(1, what)?[0])
    }

    pub fn bool(&mut self, what: &str) -> CdrResult<bool> {
        match self.u8(what)? {
            0 => Ok(false),
            1 => Ok(true),
            v => {
                self.pos -= 1;
                self.error(format!("{what}: {v} is not a boolean (0 or 1)"))
            }
        }
    }

    pub fn u32(&mut self, what: &str) -> CdrResult<u32> {
        let b = self.array::<4>(what)?;
        Ok(if self.little_endian { u32::from_le_bytes(b) } else { u32::from_be_bytes(b) })
    }

    pub fn i32(&mut self, what: &str) -> CdrResult<i32> {
        Ok(self.u32(what)? as i32)
    }

    pub fn f64(&mut self, what: &str) -> CdrResult<f64> {
        let b = self.array::<8>(what)?;
        Ok(if self.little_endian { f64::from_le_bytes(b) } else { f64::from_be_bytes(b) })
    }

    /// A sequence's or string's length, checked against the bytes left (each element at least
    /// `min_element` bytes), so that a corrupt length reserves nothing.
    fn length(&mut self, what: &str, min_element: usize) -> CdrResult<usize> {
        let n = self.u32(what)? as usize;
        let left = self.data.len() - self.pos;
        if n.saturating_mul(min_element.max(1)) > left {
            self.pos -= 4;
            return self.error(format!(
                "{what}: length {n} is longer than the {left} bytes left in the message"
            ));
        }
        Ok(n)
    }

    /// A string: `u32` length counting its terminating NUL, the bytes, the NUL.
    pub fn string(&mut self, what: &str) -> CdrResult<String> {
        let n = self.length(what, 1)?;
        if n == 0 {
            // Some writers encode the empty string with no terminator.
            return Ok(String::new());
        }
        let start = self.pos;
        let bytes = self.take(n, what)?;
        let (text, nul) = bytes.split_at(n - 1);
        if nul != [0] || text.contains(&0) {
            self.pos = start;
            return self.error(format!("{what}: a string not ended by one NUL byte"));
        }
        match std::str::from_utf8(text) {
            Ok(s) => Ok(s.to_string()),
            Err(_) => {
                self.pos = start;
                self.error(format!("{what}: a string that is not UTF-8"))
            }
        }
    }

    /// A `uint8[]`: `u32` length and the bytes, borrowed.
    pub fn bytes(&mut self, what: &str) -> CdrResult<&'a [u8]> {
        let n = self.length(what, 1)?;
        self.take(n, what)
    }

    /// A `float64[]` of any length.
    pub fn f64_seq(&mut self, what: &str) -> CdrResult<Vec<f64>> {
        let n = self.length(what, 8)?;
        (0..n).map(|_| self.f64(what)).collect()
    }

    /// A `float64[N]`.
    pub fn f64_array<const N: usize>(&mut self, what: &str) -> CdrResult<[f64; N]> {
        let mut out = [0.0; N];
        for x in &mut out {
            *x = self.f64(what)?;
        }
        Ok(out)
    }

    /// A sequence's element count (elements of at least `min_element` bytes).
    pub fn seq_len(&mut self, what: &str, min_element: usize) -> CdrResult<usize> {
        self.length(what, min_element)
    }
}

/// A writer of the same encoding, little-endian: the tests' messages (and the fuzz target's
/// seeds) are built with it.
#[derive(Default)]
pub struct CdrWriter {
    pub buf: Vec<u8>,
    big_endian: bool,
}

impl CdrWriter {
    pub fn new(little_endian: bool) -> Self {
        let buf = vec![0, u8::from(little_endian), 0, 0];
        Self { buf, big_endian: !little_endian }
    }
    fn align(&mut self, n: usize) {
        while !(self.buf.len() - HEADER_LEN).is_multiple_of(n) {
            self.buf.push(0);
        }
    }
    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        let b = if self.big_endian { v.to_be_bytes() } else { v.to_le_bytes() };
        self.buf.extend_from_slice(&b);
        self
    }
    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.u32(v as u32)
    }
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        let b = if self.big_endian { v.to_be_bytes() } else { v.to_le_bytes() };
        self.buf.extend_from_slice(&b);
        self
    }
    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
        self
    }
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        self.u32(b.len() as u32);
        self.buf.extend_from_slice(b);
        self
    }
    pub fn f64s(&mut self, v: &[f64]) -> &mut Self {
        for &x in v {
            self.f64(x);
        }
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A std_msgs/Header then a float64, laid out by hand: stamp 7 s 9 ns, frame "ab" (15
    /// bytes after the encapsulation header), one byte of padding, 1.5.
    #[test]
    fn reads_a_hand_laid_message_little_and_big_endian() {
        let mut le = vec![0u8, 1, 0, 0];
        le.extend_from_slice(&7i32.to_le_bytes());
        le.extend_from_slice(&9u32.to_le_bytes());
        le.extend_from_slice(&3u32.to_le_bytes());
        le.extend_from_slice(b"ab\0");
        // 15 bytes after the header; a float64 is aligned to 16.
        le.push(0);
        le.extend_from_slice(&1.5f64.to_le_bytes());
        let mut r = CdrReader::new(&le).unwrap();
        assert_eq!(r.i32("sec").unwrap(), 7);
        assert_eq!(r.u32("nsec").unwrap(), 9);
        assert_eq!(r.string("frame").unwrap(), "ab");
        assert_eq!(r.f64("x").unwrap(), 1.5);
        assert_eq!(r.position(), le.len());

        let mut w = CdrWriter::new(false);
        w.i32(7).u32(9).string("ab").f64(1.5);
        assert_eq!(&w.buf[..2], &[0, 0]);
        let mut r = CdrReader::new(&w.buf).unwrap();
        assert!(!r.little_endian());
        assert_eq!(r.i32("sec").unwrap(), 7);
        assert_eq!(r.u32("nsec").unwrap(), 9);
        assert_eq!(r.string("frame").unwrap(), "ab");
        assert_eq!(r.f64("x").unwrap(), 1.5);
    }

    #[test]
    fn a_length_past_the_end_is_an_error_not_an_allocation() {
        let mut w = CdrWriter::new(true);
        w.u32(u32::MAX);
        let mut r = CdrReader::new(&w.buf).unwrap();
        let e = r.bytes("data").unwrap_err();
        assert!(e.what.contains("longer than"), "{e}");
        let mut r = CdrReader::new(&w.buf).unwrap();
        assert!(r.f64_seq("d").is_err());
        assert!(CdrReader::new(&[0, 1]).is_err());
        assert!(CdrReader::new(&[0, 7, 0, 0]).unwrap_err().what.contains("not plain CDR"));
    }

    #[test]
    fn strings_must_end_with_one_nul_and_be_utf8() {
        let mut w = CdrWriter::new(true);
        w.u32(3);
        w.buf.extend_from_slice(b"abc");
        assert!(CdrReader::new(&w.buf).unwrap().string("s").is_err());
        let mut w = CdrWriter::new(true);
        w.u32(3);
        w.buf.extend_from_slice(&[0xff, 0xfe, 0]);
        assert!(CdrReader::new(&w.buf).unwrap().string("s").unwrap_err().what.contains("UTF-8"));
        let mut w = CdrWriter::new(true);
        w.u8(2);
        assert!(CdrReader::new(&w.buf).unwrap().bool("b").is_err());
    }
}
