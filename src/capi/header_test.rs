//! The hand-kept header `include/fivebar.h` against the Rust definitions in
//! `lib.rs`: the same functions with the same C signatures, the same result
//! codes with the same values, the same constant, and a `/** ... */` comment
//! before every item of the header.

const HEADER: &str = include_str!("include/fivebar.h");
const SOURCE: &str = include_str!("lib.rs");

/// The header with every comment blanked out (same offsets, newlines kept).
fn code_only(h: &str) -> String {
    let b = h.as_bytes();
    let mut out = String::with_capacity(h.len());
    let mut i = 0;
    while i < b.len() {
        if b[i..].starts_with(b"/*") {
            let end = h[i + 2..].find("*/").map_or(b.len(), |e| i + 2 + e + 2);
            out.extend(
                h[i..end]
                    .chars()
                    .map(|c| if c == '\n' { '\n' } else { ' ' }),
            );
            i = end;
        } else if b[i..].starts_with(b"//") {
            let end = h[i..].find('\n').map_or(b.len(), |e| i + e);
            out.extend(std::iter::repeat_n(' ', end - i));
            i = end;
        } else {
            let c = h[i..].chars().next().unwrap_or(' ');
            out.push(c);
            i += c.len_utf8();
        }
    }
    out
}

/// Whether the line holding byte `pos` comes right after a `/** ... */` comment.
fn documented(pos: usize) -> bool {
    let line_start = HEADER[..pos].rfind('\n').map_or(0, |i| i + 1);
    let before = HEADER[..line_start].trim_end();
    before.ends_with("*/")
        && before
            .rfind("/*")
            .is_some_and(|open| HEADER[open..].starts_with("/**"))
}

/// One spelling of a C type: tokens separated by one space, stars joined
/// (`const char *`, `fivebar_model **`).
fn canonical(t: &str) -> String {
    t.replace('*', " * ")
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
        .replace("* *", "**")
}

/// The C spelling of a Rust type of the interface.
fn c_type(rust: &str) -> String {
    let r = rust.trim();
    if let Some(inner) = r.strip_prefix("*const ") {
        // A pointer to a const pointer is `T *const *` in C.
        if inner.trim_start().starts_with('*') {
            return canonical(&format!("{} const *", c_type(inner)));
        }
        return canonical(&format!("const {} *", c_type(inner)));
    }
    if let Some(inner) = r.strip_prefix("*mut ") {
        return canonical(&format!("{} *", c_type(inner)));
    }
    match r {
        "c_char" => "char",
        "c_int" => "int",
        "u8" => "uint8_t",
        "f64" => "double",
        "usize" => "size_t",
        "fivebar_model" => "fivebar_model",
        "fivebar_rehomer" => "fivebar_rehomer",
        "fivebar_rehome_result" => "fivebar_rehome_result",
        "fivebar_result" => "fivebar_result",
        other => panic!("no C spelling for the Rust type `{other}`: extend c_type"),
    }
    .to_string()
}

/// `(name, "ret name(type name, ...)")` of every function the header declares,
/// with the byte offset of its line.
fn header_functions() -> Vec<(String, String, usize)> {
    let code = code_only(HEADER);
    let mut out = Vec::new();
    let mut from = 0;
    while let Some(k) = code[from..].find("fivebar_") {
        let start = from + k;
        let name_len = code[start..]
            .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
            .unwrap_or(0);
        let name = &code[start..start + name_len];
        from = start + name_len.max(1);
        if !code[from..].trim_start().starts_with('(') {
            continue;
        }
        let line_start = code[..start].rfind('\n').map_or(0, |i| i + 1);
        let end = from + code[from..].find(';').expect("a prototype ends with ;");
        let decl = code[line_start..end]
            .split_whitespace()
            .collect::<Vec<_>>()
            .join(" ");
        let open = decl.find('(').unwrap();
        let ret = canonical(decl[..open].trim().trim_end_matches(name));
        let params: Vec<String> = decl[open + 1..decl.len() - 1]
            .split(',')
            .map(str::trim)
            .filter(|p| !p.is_empty() && *p != "void")
            .map(|p| {
                let split = p
                    .rfind(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
                    .expect("a parameter has a type and a name");
                format!("{} {}", canonical(&p[..=split]), &p[split + 1..])
            })
            .collect();
        out.push((
            name.to_string(),
            format!("{ret} {name}({})", params.join(", ")),
            line_start,
        ));
        from = end;
    }
    out
}

/// The same for every `#[no_mangle]` function of `lib.rs`, in C spelling.
fn rust_functions() -> Vec<(String, String)> {
    let mut out = Vec::new();
    for chunk in SOURCE.split("#[no_mangle]").skip(1) {
        let at = chunk.find("fn ").expect("#[no_mangle] precedes a fn") + 3;
        let open = at + chunk[at..].find('(').unwrap();
        let close = open + chunk[open..].find(')').unwrap();
        let name = chunk[at..open].trim();
        let body = chunk[close..].find('{').map_or(close, |b| close + b);
        let ret = chunk[close + 1..body]
            .trim()
            .strip_prefix("->")
            .map_or("void".to_string(), c_type);
        let params: Vec<String> = chunk[open + 1..close]
            .split(',')
            .map(str::trim)
            .filter(|p| !p.is_empty())
            .map(|p| {
                let (n, t) = p.split_once(':').expect("a parameter `name: Type`");
                format!("{} {}", c_type(t), n.trim())
            })
            .collect();
        out.push((
            name.to_string(),
            format!("{ret} {name}({})", params.join(", ")),
        ));
    }
    out
}

/// `(name, value)` of the entries of `enum fivebar_result` in `text`, which
/// must be comment-free.
fn enum_entries(text: &str, open: &str) -> Vec<(String, i64)> {
    let start = text.find(open).expect("the fivebar_result enum") + open.len();
    let end = start + text[start..].find('}').unwrap();
    text[start..end]
        .split(',')
        .map(str::trim)
        .filter(|e| !e.is_empty())
        .map(|e| {
            let (n, v) = e.split_once('=').expect("an explicit value");
            (
                n.trim().to_string(),
                v.trim().parse().expect("an integer value"),
            )
        })
        .collect()
}

#[test]
fn header_declares_exactly_the_exported_functions() {
    let mut header: Vec<(String, String)> = header_functions()
        .into_iter()
        .map(|(n, s, _)| (n, s))
        .collect();
    let mut rust = rust_functions();
    assert!(rust.len() >= 10, "found only {} functions", rust.len());
    header.sort();
    rust.sort();
    assert_eq!(header, rust, "include/fivebar.h and lib.rs disagree");
}

#[test]
fn header_result_codes_and_constants_are_the_rust_ones() {
    let rust_src: String = SOURCE
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n");
    let rust = enum_entries(&rust_src, "pub enum fivebar_result {");
    let header = enum_entries(&code_only(HEADER), "typedef enum fivebar_result {");
    assert_eq!(header, rust);
    let values: Vec<i64> = (0..rust.len() as i64).collect();
    assert_eq!(
        rust.iter().map(|e| e.1).collect::<Vec<_>>(),
        values,
        "codes are 0, 1, 2, ... (fivebar_result_text's table relies on it)"
    );
    for (name, v) in &rust {
        assert!(
            super::result_text(*v as std::ffi::c_int).is_some(),
            "{name} has no text"
        );
    }
    let code = code_only(HEADER);
    let defines: Vec<(&str, &str)> = code
        .lines()
        .filter_map(|l| l.trim().strip_prefix("#define "))
        .filter_map(|d| d.split_once(' '))
        .collect();
    assert_eq!(
        defines,
        [(
            "FIVEBAR_SAMPLE_COLUMNS",
            super::FIVEBAR_SAMPLE_COLUMNS.to_string().as_str()
        )]
    );
    assert_eq!(super::FIVEBAR_SAMPLE_COLUMNS, 7);
}

#[test]
fn every_item_of_the_header_is_documented() {
    let code = code_only(HEADER);
    let mut items: Vec<(String, usize)> = header_functions()
        .into_iter()
        .map(|(n, _, at)| (n, at))
        .collect();
    for marker in [
        "typedef enum fivebar_result",
        "typedef struct fivebar_model",
        "typedef struct fivebar_rehomer",
        "typedef struct fivebar_rehome_result",
        "#define FIVEBAR_SAMPLE_COLUMNS",
    ] {
        items.push((marker.to_string(), code.find(marker).expect(marker)));
    }
    let open = "typedef enum fivebar_result {";
    let body = code.find(open).unwrap() + open.len();
    for (name, _) in enum_entries(&code, open) {
        items.push((name.clone(), body + code[body..].find(&name).unwrap()));
    }
    assert!(items.len() >= 23, "{items:?}");
    let undocumented: Vec<&str> = items
        .iter()
        .filter(|(_, at)| !documented(*at))
        .map(|(n, _)| n.as_str())
        .collect();
    assert!(
        undocumented.is_empty(),
        "no /** */ comment before: {undocumented:?}"
    );
}

#[test]
fn the_checks_can_fail() {
    assert!(!documented(HEADER.find("#include <stddef.h>").unwrap()));
    assert_eq!(c_type("*mut *mut fivebar_model"), "fivebar_model **");
    assert_eq!(c_type("*const c_char"), "const char *");
    assert_eq!(c_type("*const *const c_char"), "const char * const *");
    let f = header_functions();
    let predict = f.iter().find(|(n, _, _)| n == "fivebar_predict").unwrap();
    assert_eq!(
        predict.1,
        "fivebar_result fivebar_predict(const fivebar_model * model, const double * samples, \
         size_t n_samples, double * time_s, double * xy_mm, size_t steps)"
    );
}
