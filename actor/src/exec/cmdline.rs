//! Splitting a driver command line (`exec:<command line>`) into words, with
//! a small, documented subset of POSIX shell quoting. No shell is run: there
//! is no variable expansion, globbing, piping or redirection (run
//! `sh -c '...'` as the command for those).
//!
//! Rules:
//! - words are separated by runs of spaces, tabs or newlines;
//! - inside single quotes every character is literal, up to the next `'`;
//! - inside double quotes `\"` and `\\` stand for `"` and `\`, any other
//!   backslash is literal;
//! - outside quotes a backslash makes the next character literal;
//! - quoted and unquoted parts next to each other join into one word
//!   (`--name='a b'` is one word `--name=a b`), and `''` is an empty word.

/// Splits `line` into words (see the module docs); an unterminated quote
/// or a trailing backslash is an error saying which.
pub fn split_command(line: &str) -> Result<Vec<String>, String> {
    let mut words = Vec::new();
    let mut word = String::new();
    let mut in_word = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            ' ' | '\t' | '\n' | '\r' => {
                if in_word {
                    words.push(std::mem::take(&mut word));
                    in_word = false;
                }
            }
            '\'' => {
                in_word = true;
                loop {
                    match chars.next() {
                        Some('\'') => break,
                        Some(c) => word.push(c),
                        None => return Err(format!("unterminated single quote in command line {line:?}")),
                    }
                }
            }
            '"' => {
                in_word = true;
                loop {
                    match chars.next() {
                        Some('"') => break,
                        Some('\\') => match chars.peek() {
                            Some(&c @ ('"' | '\\')) => {
                                word.push(c);
                                chars.next();
                            }
                            _ => word.push('\\'),
                        },
                        Some(c) => word.push(c),
                        None => return Err(format!("unterminated double quote in command line {line:?}")),
                    }
                }
            }
            '\\' => {
                in_word = true;
                match chars.next() {
                    Some(c) => word.push(c),
                    None => return Err(format!("trailing backslash in command line {line:?}")),
                }
            }
            c => {
                in_word = true;
                word.push(c);
            }
        }
    }
    if in_word {
        words.push(word);
    }
    Ok(words)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn split(s: &str) -> Vec<String> {
        split_command(s).unwrap()
    }

    #[test]
    fn splits_like_a_shell() {
        assert_eq!(split("  python3  robot_driver.py --port /dev/ttyUSB0 "), ["python3", "robot_driver.py", "--port", "/dev/ttyUSB0"]);
        assert_eq!(split("a 'b c' \"d e\" f\\ g"), ["a", "b c", "d e", "f g"]);
        assert_eq!(split("--name='a b'x \"\" ''"), ["--name=a bx", "", ""]);
        assert_eq!(split(r#"'it''s' "say \"hi\" \\ \n" 'a\b'"#), ["its", "say \"hi\" \\ \\n", "a\\b"]);
        assert_eq!(split("$HOME *.py"), ["$HOME", "*.py"], "no expansion");
        assert!(split("").is_empty());
    }

    #[test]
    fn unterminated_quotes_are_errors() {
        assert!(split_command("a 'b").unwrap_err().contains("unterminated single quote"));
        assert!(split_command("a \"b").unwrap_err().contains("unterminated double quote"));
        assert!(split_command("a \\").unwrap_err().contains("trailing backslash"));
    }
}
