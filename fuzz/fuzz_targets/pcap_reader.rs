//! pcap / pcapng captures: `PcapReader` over the whole input and
//! `PcapStream` over a reader that hands out the same bytes a few at a time,
//! checked against each other.
//!
//! The two share the container parser but not the buffering: the stream
//! refills mid-record at every chunk boundary the first byte chooses, which
//! is where an off-by-one would hide. Both must yield the same datagrams,
//! the same counters and end the same way.
#![no_main]

use std::io::Read;

use libfuzzer_sys::fuzz_target;
use velodyne::pcap::{OwnedDatagram, PcapReader, PcapStream};

/// Hands out at most `chunk` bytes per `read`, like a pipe or socket.
struct Trickle<'a> {
    rest: &'a [u8],
    chunk: usize,
}

impl Read for Trickle<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = buf.len().min(self.chunk).min(self.rest.len());
        buf[..n].copy_from_slice(&self.rest[..n]);
        self.rest = &self.rest[n..];
        Ok(n)
    }
}

/// Datagrams in order, then how it ended: `None` at a clean end, else the
/// error text.
type Outcome = (Vec<OwnedDatagram>, Option<String>);

fuzz_target!(|data: &[u8]| {
    let Some((&selector, capture)) = data.split_first() else {
        return;
    };
    // 1..=64 bytes per read, or everything at once.
    let chunk = if selector == 0 {
        usize::MAX
    } else {
        usize::from(selector % 64) + 1
    };

    let whole: Result<(Outcome, _), String> = PcapReader::new(capture)
        .map_err(|e| e.to_string())
        .map(|mut reader| {
            let mut found = Vec::new();
            let mut end = None;
            for item in reader.by_ref() {
                match item {
                    Ok(d) => {
                        assert!(
                            d.offset < capture.len() as u64,
                            "datagram offset past the input"
                        );
                        found.push(d.to_owned());
                    }
                    Err(e) => {
                        end = Some(e.to_string());
                        break;
                    }
                }
            }
            // A finished reader stays finished.
            assert!(reader.next().is_none(), "reader yielded past its end");
            let stats = *reader.stats();
            assert_eq!(
                stats.udp,
                found.len() as u64,
                "udp counter vs datagrams yielded"
            );
            ((found, end), stats)
        });

    let streamed: Result<(Outcome, _), String> = PcapStream::new(Trickle {
        rest: capture,
        chunk,
    })
    .map_err(|e| e.to_string())
    .map(|mut stream| {
        let mut found = Vec::new();
        let mut end = None;
        while let Some(item) = stream.next_datagram() {
            match item {
                Ok(d) => found.push(d.to_owned()),
                Err(e) => {
                    end = Some(e.to_string());
                    break;
                }
            }
        }
        assert!(
            stream.next_datagram().is_none(),
            "stream yielded past its end"
        );
        ((found, end), *stream.stats())
    });

    match (&whole, &streamed) {
        (Ok(((a, a_end), a_stats)), Ok(((b, b_end), b_stats))) => {
            assert_eq!(a.len(), b.len(), "datagram count: slice vs stream");
            assert_eq!(a, b, "datagrams: slice vs stream");
            assert_eq!(a_stats, b_stats, "counters: slice vs stream");
            assert_eq!(
                a_end.is_some(),
                b_end.is_some(),
                "ending: slice {a_end:?}, stream {b_end:?}"
            );
        }
        (Err(_), Err(_)) => {}
        _ => panic!(
            "header accepted by one reader only: slice {:?}, stream {:?}",
            whole.as_ref().err(),
            streamed.as_ref().err()
        ),
    }
});
