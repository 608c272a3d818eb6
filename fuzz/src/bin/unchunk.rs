//! Not a fuzz target: `unchunk IN.mcap OUT.mcap` rewrites an episode's messages without chunks
//! (each message a top-level record), for the `viz` target's seeds. Chunks carry a CRC that the
//! reader checks, so nearly every mutation inside a chunk stops at the reader; without chunks
//! the fuzzer's mutations reach the model, the oracle and the logging.
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let [_, input, output] = args.as_slice() else {
        return Err("usage: unchunk IN.mcap OUT.mcap".into());
    };
    let bytes = std::fs::read(input)?;
    let file = std::io::BufWriter::new(std::fs::File::create(output)?);
    let mut w = mcap::WriteOptions::new()
        .use_chunks(false)
        .compression(None)
        .profile("")
        .create(file)?;
    for message in mcap::MessageStream::new(&bytes)? {
        w.write(&message?)?;
    }
    w.finish()?;
    Ok(())
}
