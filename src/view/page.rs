//! The node's page: one HTML file, its script and style, and uPlot 1.6.32
//! (MIT, vendored from npm with its licence: no CDN, works offline).
//! Served at `/` by the view's server on the WebSocket's port.

const INDEX: &[u8] = include_bytes!("page/index.html");
const SCRIPT: &[u8] = include_bytes!("page/view.js");
const UPLOT: &[u8] = include_bytes!("page/uPlot.iife.min.js");
const UPLOT_CSS: &[u8] = include_bytes!("page/uPlot.min.css");
const UPLOT_LICENSE: &[u8] = include_bytes!("page/uPlot.LICENSE");

/// The file at `path`: its content type and bytes.
pub fn asset(path: &str) -> Option<(&'static str, &'static [u8])> {
    Some(match path {
        "/" | "/index.html" => ("text/html; charset=utf-8", INDEX),
        "/view.js" => ("text/javascript; charset=utf-8", SCRIPT),
        "/uPlot.iife.min.js" => ("text/javascript; charset=utf-8", UPLOT),
        "/uPlot.min.css" => ("text/css; charset=utf-8", UPLOT_CSS),
        "/uPlot.LICENSE" => ("text/plain; charset=utf-8", UPLOT_LICENSE),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_page_names_only_files_it_serves() {
        let index = std::str::from_utf8(super::INDEX).unwrap();
        for src in index.split(['"', '\'']).filter(|s| s.starts_with('/') && s.len() > 1) {
            assert!(super::asset(src).is_some(), "{src} is referenced by the page but not served");
        }
        assert!(!index.contains("http://") && !index.contains("https://"), "no file from elsewhere: the page works offline");
    }
}
