//! The little-endian C numbers that binary log formats store (ULog's base types and DataFlash's
//! format characters both name them): their size and how their bytes become an f64 or a u64.
//! Every read is a checked slice: bytes past the end give None, never a panic.

/// A little-endian integer or IEEE float of 1 to 8 bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Number {
    /// int8.
    I8,
    /// uint8.
    U8,
    /// int16.
    I16,
    /// uint16.
    U16,
    /// int32.
    I32,
    /// uint32.
    U32,
    /// int64.
    I64,
    /// uint64.
    U64,
    /// float.
    F32,
    /// double.
    F64,
}

#[inline]
fn array<const N: usize>(b: &[u8], off: usize) -> Option<[u8; N]> {
    b.get(off..off.checked_add(N)?)?.try_into().ok()
}

impl Number {
    /// Bytes the number takes.
    pub fn size(self) -> usize {
        match self {
            Number::I8 | Number::U8 => 1,
            Number::I16 | Number::U16 => 2,
            Number::I32 | Number::U32 | Number::F32 => 4,
            Number::I64 | Number::U64 | Number::F64 => 8,
        }
    }

    /// True for the integer types (every type but the floats).
    pub fn is_integer(self) -> bool {
        !matches!(self, Number::F32 | Number::F64)
    }

    /// The value at `off` in `b` as f64 (64-bit integers lose precision above 2^53); None when
    /// `b` is too short.
    #[inline(always)]
    pub fn read_f64(self, b: &[u8], off: usize) -> Option<f64> {
        Some(match self {
            Number::I8 => f64::from(i8::from_le_bytes(array(b, off)?)),
            Number::U8 => f64::from(*b.get(off)?),
            Number::I16 => f64::from(i16::from_le_bytes(array(b, off)?)),
            Number::U16 => f64::from(u16::from_le_bytes(array(b, off)?)),
            Number::I32 => f64::from(i32::from_le_bytes(array(b, off)?)),
            Number::U32 => f64::from(u32::from_le_bytes(array(b, off)?)),
            Number::I64 => i64::from_le_bytes(array(b, off)?) as f64,
            Number::U64 => u64::from_le_bytes(array(b, off)?) as f64,
            Number::F32 => f64::from(f32::from_le_bytes(array(b, off)?)),
            Number::F64 => f64::from_le_bytes(array(b, off)?),
        })
    }

    /// The bits at `off` as an unsigned integer of the type's width (a signed value's bits,
    /// zero-extended), for timestamps; None for floats or when `b` is too short.
    #[inline(always)]
    pub fn read_u64(self, b: &[u8], off: usize) -> Option<u64> {
        Some(match self {
            Number::U64 | Number::I64 => u64::from_le_bytes(array(b, off)?),
            Number::U32 | Number::I32 => u64::from(u32::from_le_bytes(array(b, off)?)),
            Number::U16 | Number::I16 => u64::from(u16::from_le_bytes(array(b, off)?)),
            Number::U8 | Number::I8 => u64::from(*b.get(off)?),
            Number::F32 | Number::F64 => return None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: [Number; 10] = [
        Number::I8,
        Number::U8,
        Number::I16,
        Number::U16,
        Number::I32,
        Number::U32,
        Number::I64,
        Number::U64,
        Number::F32,
        Number::F64,
    ];

    #[test]
    fn each_type_reads_its_own_bytes() {
        let b = [0xFFu8; 8];
        let want = [
            -1.0,
            255.0,
            -1.0,
            65535.0,
            -1.0,
            4294967295.0,
            -1.0,
            u64::MAX as f64,
        ];
        for (ty, w) in ALL.iter().zip(want) {
            assert_eq!(ty.read_f64(&b, 0), Some(w), "{ty:?}");
            assert_eq!(ty.read_f64(&b[..ty.size() - 1], 0), None, "{ty:?} short");
        }
        assert_eq!(Number::F32.read_f64(&1.5f32.to_le_bytes(), 0), Some(1.5));
        assert_eq!(
            Number::F64.read_f64(&(-2.25f64).to_le_bytes(), 0),
            Some(-2.25)
        );
        assert_eq!(Number::I16.read_u64(&b, 0), Some(0xFFFF));
        assert_eq!(Number::F32.read_u64(&b, 0), None);
        assert_eq!(Number::U64.read_f64(&b, usize::MAX), None);
    }
}
