//! Several named files in one byte string: `[name length u8][name][length u32 LE][bytes]`
//! records. The fuzz targets that read more than one file (weights + config, a checkpoint
//! directory) take their input in this form (`fuzz/`), and so does their replay test.

/// Split `data` into named files: a sequence of `[name length u8][name][length u32 LE][bytes]`
/// records (names are restricted to `[A-Za-z0-9._-]`, so they stay inside `dir`). Stops at the
/// first record that does not fit. Used by the targets that read several files (weights +
/// config, a checkpoint directory).
pub fn unpack(mut data: &[u8]) -> Vec<(String, &[u8])> {
    let mut out = Vec::new();
    while let Some((&n, rest)) = data.split_first() {
        let n = n as usize;
        if rest.len() < n + 4 {
            break;
        }
        let (name, rest) = rest.split_at(n);
        let Ok(name) = std::str::from_utf8(name) else {
            break;
        };
        if name.is_empty()
            || name.starts_with('.')
            || !name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'))
        {
            break;
        }
        let len = u32::from_le_bytes([rest[0], rest[1], rest[2], rest[3]]) as usize;
        let rest = &rest[4..];
        if rest.len() < len {
            break;
        }
        out.push((name.to_owned(), &rest[..len]));
        data = &rest[len..];
    }
    out
}

/// The inverse of [`unpack`] (for writing seeds).
///
/// # Panics
/// If a name is longer than 255 bytes or a file longer than `u32::MAX` bytes.
pub fn pack(files: &[(&str, &[u8])]) -> Vec<u8> {
    let mut out = Vec::new();
    for (name, bytes) in files {
        out.push(u8::try_from(name.len()).expect("name of at most 255 bytes"));
        out.extend_from_slice(name.as_bytes());
        out.extend_from_slice(
            &u32::try_from(bytes.len())
                .expect("file under 4 GiB")
                .to_le_bytes(),
        );
        out.extend_from_slice(bytes);
    }
    out
}
