//! The one hexadecimal codec of tiltfuse (signing keys, snapshots kept in recordings).
//!
//! Strict: only the digits `[0-9a-fA-F]`, two per byte, no sign, prefix or whitespace (callers
//! trim file contents themselves), and the exact length when a fixed size is expected. Nothing
//! here slices text by byte offsets, so no input can make it panic.

use thiserror::Error;

/// Why text is not the hexadecimal encoding that was expected.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum HexError {
    /// A character other than `[0-9a-fA-F]` (`position` counts characters from 0).
    #[error("character {position} (`{found}`) is not a hex digit [0-9a-fA-F]")]
    NotHex {
        /// Index of the character (in characters, not bytes).
        position: usize,
        /// The character.
        found: char,
    },
    /// An odd number of hex digits: the last byte is incomplete.
    #[error("odd number of hex digits ({0})")]
    OddLength(usize),
    /// A fixed-size value of another length.
    #[error("expected {expected} hex digits, found {found}")]
    WrongLength {
        /// Digits expected (twice the byte count).
        expected: usize,
        /// Digits found.
        found: usize,
    },
}

/// Lower-case hex of `bytes`, two digits per byte.
pub fn encode(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut out = String::with_capacity(2 * bytes.len());
    for &b in bytes {
        out.push(char::from(DIGITS[usize::from(b >> 4)]));
        out.push(char::from(DIGITS[usize::from(b & 0x0f)]));
    }
    out
}

fn nibble(c: char) -> Option<u8> {
    // `to_digit(16)` takes exactly [0-9a-fA-F]; the value is below 16.
    c.to_digit(16).and_then(|d| u8::try_from(d).ok())
}

/// The bytes of hex text (any even number of digits, upper or lower case).
pub fn decode(text: &str) -> Result<Vec<u8>, HexError> {
    let mut out = Vec::with_capacity(text.len() / 2);
    let mut high: Option<u8> = None;
    let mut digits = 0usize;
    for (position, found) in text.chars().enumerate() {
        let d = nibble(found).ok_or(HexError::NotHex { position, found })?;
        digits += 1;
        match high.take() {
            None => high = Some(d),
            Some(h) => out.push((h << 4) | d),
        }
    }
    if high.is_some() {
        return Err(HexError::OddLength(digits));
    }
    Ok(out)
}

/// Exactly `N` bytes of hex text (`2 * N` digits).
pub fn decode_array<const N: usize>(text: &str) -> Result<[u8; N], HexError> {
    let bytes = decode(text).map_err(|e| match e {
        HexError::OddLength(found) => HexError::WrongLength {
            expected: 2 * N,
            found,
        },
        other => other,
    })?;
    <[u8; N]>::try_from(bytes.as_slice()).map_err(|_| HexError::WrongLength {
        expected: 2 * N,
        found: 2 * bytes.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn round_trips_both_cases() {
        assert_eq!(encode(&[0x00, 0x9d, 0xff, 0x1a]), "009dff1a");
        assert_eq!(decode("009dff1a").unwrap(), vec![0x00, 0x9d, 0xff, 0x1a]);
        assert_eq!(decode("009DFF1A").unwrap(), vec![0x00, 0x9d, 0xff, 0x1a]);
        assert_eq!(decode("").unwrap(), Vec::<u8>::new());
        assert_eq!(decode_array::<2>("abCD").unwrap(), [0xab, 0xcd]);
    }

    #[test]
    fn anything_but_hex_digits_is_named() {
        // `u8::from_str_radix` accepts a sign: "+f" is 15 there, not here.
        assert_eq!(
            decode("+f"),
            Err(HexError::NotHex {
                position: 0,
                found: '+'
            })
        );
        assert_eq!(
            decode("0x12"),
            Err(HexError::NotHex {
                position: 1,
                found: 'x'
            })
        );
        assert!(decode(" 12").is_err() && decode("12\n").is_err());
        // 64 bytes, 33 characters: named by character, no byte-offset slicing.
        let accented = format!("a{}a", "é".repeat(31));
        assert_eq!(accented.len(), 64);
        let err = decode_array::<32>(&accented).unwrap_err();
        assert_eq!(
            err,
            HexError::NotHex {
                position: 1,
                found: 'é'
            }
        );
        assert!(err.to_string().contains("character 1 (`é`)"), "{err}");
    }

    #[test]
    fn lengths_are_exact() {
        assert_eq!(decode("abc"), Err(HexError::OddLength(3)));
        assert_eq!(
            decode_array::<32>("abc"),
            Err(HexError::WrongLength {
                expected: 64,
                found: 3
            })
        );
        assert_eq!(
            decode_array::<2>("abcdef"),
            Err(HexError::WrongLength {
                expected: 4,
                found: 6
            })
        );
    }

    proptest! {
        #[test]
        fn any_text_is_an_answer_never_a_panic(text in "\\PC{0,80}") {
            let _ = decode(&text);
            let _ = decode_array::<32>(&text);
        }

        #[test]
        fn bytes_round_trip(bytes in proptest::collection::vec(any::<u8>(), 0..64)) {
            prop_assert_eq!(decode(&encode(&bytes)).unwrap(), bytes);
        }
    }
}
