//! The HTTP endpoints' server (the metrics here, the CLI's viewer): an
//! axum router served from one thread of its own, on a current-thread
//! tokio runtime. HTTP/1.1 parsing and keep-alive are hyper's; any number
//! of idle, slow or streaming clients share that one thread (no thread per
//! connection), and a request is answered while others wait on theirs.

use std::net::SocketAddr;

use anyhow::{Context, Result};

/// Binds `addr` now (so that a bad or taken address is refused before any
/// work starts) and serves `router` on it from a thread named `what` until
/// the process exits. Returns the bound address (`…:0` picks a port).
pub fn serve(addr: &str, what: &str, router: axum::Router) -> Result<SocketAddr> {
    let listener =
        std::net::TcpListener::bind(addr).with_context(|| format!("{what} address {addr}"))?;
    listener.set_nonblocking(true)?;
    let bound = listener.local_addr()?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_io()
        .enable_time()
        .build()
        .context("the HTTP server's runtime")?;
    let name = what.to_string();
    std::thread::Builder::new()
        .name(format!("{what}-http"))
        .spawn(move || {
            runtime.block_on(async move {
                let served = match tokio::net::TcpListener::from_std(listener) {
                    Ok(l) => axum::serve(l, router).await,
                    Err(e) => Err(e),
                };
                if let Err(e) = served {
                    tracing::error!("the {name} server stopped: {e}");
                }
            })
        })?;
    Ok(bound)
}
