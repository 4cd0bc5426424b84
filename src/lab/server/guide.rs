//! The teacher's guide in the browser: `GET /guide/` renders the source tree's
//! `docs/teaching.md` as a page, and `GET /guide/PATH` any other Markdown file of `docs/` it
//! links to (rendered) or a picture or table of `docs/` (as it is). Paths are plain names
//! separated by `/` (no `..`, no hidden files), files at most [`MAX_GUIDE_FILE`] bytes, of
//! the types in [`CONTENT_TYPES`]; anything else is a 404 with a JSON error.

use super::ApiError;
use axum::extract::Path;
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Redirect, Response};
use std::path::PathBuf;

/// The documentation folder of the source tree.
pub fn default_docs_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("docs")
}

/// Largest file the guide serves [bytes] (its screenshots are ~0.5 MB).
pub(crate) const MAX_GUIDE_FILE: u64 = 8 << 20;

/// What the guide serves, by extension (Markdown is rendered to HTML).
pub(crate) const CONTENT_TYPES: [(&str, &str); 7] = [
    ("md", "text/html; charset=utf-8"),
    ("png", "image/png"),
    ("jpg", "image/jpeg"),
    ("svg", "image/svg+xml"),
    ("csv", "text/csv; charset=utf-8"),
    ("json", "application/json"),
    ("toml", "text/plain; charset=utf-8"),
];

fn not_found(path: &str) -> ApiError {
    ApiError(
        StatusCode::NOT_FOUND,
        format!(
            "no file {path:?} in the guide (docs/ of the source tree); the guide starts at /guide/"
        ),
    )
}

/// `GET /guide`: to `/guide/`, so the guide's relative links resolve.
#[utoipa::path(
    get,
    path = r#"/guide"#,
    summary = r#"The teacher's guide: to /guide/"#,
    responses(
        (status = 200, description = r#"the guide, where a client follows the redirect"#, body = String, content_type = r#"text/html"#),
        (status = 308, description = r#"to /guide/"#),
    )
)]
pub(super) async fn guide_root() -> Redirect {
    Redirect::permanent("/guide/")
}

/// `GET /guide/`: docs/teaching.md.
#[utoipa::path(
    get,
    path = r#"/guide/"#,
    summary = r#"The teacher's guide (docs/teaching.md of the source tree, rendered)"#,
    responses(
        (status = 200, description = r#"HTML"#, body = String, content_type = r#"text/html"#),
        (status = 404, description = r#"no such file in the guide"#, body = crate::lab::api::ErrorBody),
    )
)]
pub(super) async fn guide_index() -> Result<Response, ApiError> {
    serve("teaching.md").await
}

/// `GET /guide/{*path}` (a path that does not decode as UTF-8 names no file either).
#[utoipa::path(
    get,
    path = r#"/guide/{path}"#,
    summary = r#"A file of the guide's folder (docs/ of the source tree): Markdown rendered as HTML, pictures and tables as they are; plain names only, at most 8 MiB"#,
    params(
        (r#"path"# = String, Path, max_length = 200),
    ),
    responses(
        (status = 200, description = r#"the file"#, body = crate::lab::api::FileBytes, content_type = r#"application/octet-stream"#),
        (status = 404, description = r#"no such file in the guide"#, body = crate::lab::api::ErrorBody),
    )
)]
pub(super) async fn guide_file(
    path: Result<Path<String>, axum::extract::rejection::PathRejection>,
) -> Result<Response, ApiError> {
    match path {
        Ok(Path(path)) => serve(&path).await,
        Err(_) => Err(not_found("(not UTF-8)")),
    }
}

/// Whether `path` names a file below `docs/` by plain names only.
fn plain(path: &str) -> bool {
    !path.is_empty()
        && path.len() <= 200
        && path.split('/').all(|c| {
            !c.is_empty()
                && !c.starts_with('.')
                && c.chars()
                    .all(|ch| ch.is_ascii_alphanumeric() || "-_.".contains(ch))
        })
}

async fn serve(path: &str) -> Result<Response, ApiError> {
    if !plain(path) {
        return Err(not_found(path));
    }
    let ext = path.rsplit_once('.').map(|(_, e)| e).unwrap_or("");
    let Some(&(_, content_type)) = CONTENT_TYPES.iter().find(|(e, _)| *e == ext) else {
        return Err(not_found(path));
    };
    let file = default_docs_dir().join(path);
    // a symbolic link could lead out of docs/: the file, its links resolved, must lie in it
    let (Ok(real), Ok(root)) = (
        tokio::fs::canonicalize(&file).await,
        tokio::fs::canonicalize(default_docs_dir()).await,
    ) else {
        return Err(not_found(path));
    };
    if !real.starts_with(&root) {
        return Err(not_found(path));
    }
    let meta = tokio::fs::metadata(&real)
        .await
        .map_err(|_| not_found(path))?;
    if !meta.is_file() || meta.len() > MAX_GUIDE_FILE {
        return Err(not_found(path));
    }
    let bytes = tokio::fs::read(&real).await.map_err(|_| not_found(path))?;
    let body = if ext == "md" {
        let md = String::from_utf8_lossy(&bytes);
        render(&md, path).into_bytes()
    } else {
        bytes
    };
    Ok((
        [
            (header::CONTENT_TYPE, content_type),
            (header::CACHE_CONTROL, "no-cache"),
            (header::X_CONTENT_TYPE_OPTIONS, "nosniff"),
            // a picture (an SVG) or a page of the guide runs no script
            (header::CONTENT_SECURITY_POLICY, "script-src 'none'"),
        ],
        body,
    )
        .into_response())
}

/// Escape text for HTML.
fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// The page of Markdown `md` (the project's own documentation), titled by its first heading.
pub(crate) fn render(md: &str, path: &str) -> String {
    use pulldown_cmark::{html, Options, Parser};
    let title = md
        .lines()
        .find_map(|l| l.strip_prefix("# "))
        .unwrap_or(path)
        .trim();
    let mut body = String::new();
    html::push_html(
        &mut body,
        Parser::new_ext(md, Options::ENABLE_TABLES | Options::ENABLE_STRIKETHROUGH),
    );
    format!(
        "<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\
<title>{title}</title><style>{STYLE}</style></head>\n<body><nav><a href=\"/\">← back to the lab</a> · \
<a href=\"/guide/\">the teacher's guide</a></nav>\n<main>{body}</main></body></html>\n",
        title = escape(title),
    )
}

const STYLE: &str =
    "body{font:17px/1.5 system-ui,sans-serif;margin:0;background:#fafafa;color:#222}\
nav{padding:8px 16px;background:#223;color:#ddd}nav a{color:#9cf}\
main{max-width:60em;margin:0 auto;padding:8px 24px 48px}img{max-width:100%;border:1px solid #ccc}\
table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px}\
code{background:#eee;padding:0 3px}pre{background:#eee;padding:8px;overflow-x:auto}";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_plain_paths_below_docs_are_served() {
        for ok in ["teaching.md", "teaching/guide-1.png", "study/song.md"] {
            assert!(plain(ok), "{ok}");
        }
        for bad in [
            "",
            "../Cargo.toml",
            "teaching/../../src/lib.rs",
            "/etc/passwd",
            ".hidden.md",
            "a//b.md",
            "teaching/%2e%2e.md",
            "x y.md",
        ] {
            assert!(!plain(bad), "{bad}");
        }
    }

    #[test]
    fn the_guide_renders_as_a_page_with_its_pictures() {
        let md = std::fs::read_to_string(default_docs_dir().join("teaching.md")).unwrap();
        let page = render(&md, "teaching.md");
        assert!(page.starts_with("<!doctype html>"));
        assert!(page.contains("<h1>"), "headings are rendered");
        // every picture of the guide is an <img> whose file exists, relative to /guide/
        let pictures: Vec<&str> = page
            .split("<img src=\"")
            .skip(1)
            .filter_map(|s| s.split('"').next())
            .collect();
        assert!(pictures.len() >= 8, "{pictures:?}");
        for p in pictures {
            assert!(plain(p), "{p}");
            assert!(default_docs_dir().join(p).is_file(), "{p} is missing");
        }
        assert!(render("# a <b> & c\n", "x.md").contains("<title>a &lt;b&gt; &amp; c</title>"));
    }
}
