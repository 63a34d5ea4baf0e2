//! Expression syntax for dynamics: the syntax tree and its parser, shared by the tool (which
//! compiles it to a tape) and the checker (which evaluates it directly). Guarantees: a parse
//! either yields a tree whose variables are all known and whose constants are finite, or an error
//! with a 1-based column; parameters are substituted as constants at parse time.

use std::collections::BTreeMap;
use std::fmt;

/// Syntax tree. `Var(i)` indexes the variable list given to `parse` (states, then inputs).
#[derive(Clone, Debug, PartialEq)]
pub enum Expr {
    Num(f64),
    Var(usize),
    Neg(Box<Expr>),
    Bin(BinOp, Box<Expr>, Box<Expr>),
    /// Integer exponent (written as an integer literal, possibly negated).
    PowI(Box<Expr>, i32),
    /// Real exponent: `a^b = exp(b·ln a)`, defined for `a > 0`.
    Pow(Box<Expr>, Box<Expr>),
    Call(Func, Vec<Expr>),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BinOp {
    Add,
    Sub,
    Mul,
    Div,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Func {
    Sin,
    Cos,
    Tan,
    Exp,
    Log,
    Sqrt,
    Tanh,
    Abs,
    Min,
    Max,
}

impl Func {
    pub fn from_name(s: &str) -> Option<Func> {
        Some(match s {
            "sin" => Func::Sin,
            "cos" => Func::Cos,
            "tan" => Func::Tan,
            "exp" => Func::Exp,
            "log" | "ln" => Func::Log,
            "sqrt" => Func::Sqrt,
            "tanh" => Func::Tanh,
            "abs" => Func::Abs,
            "min" => Func::Min,
            "max" => Func::Max,
            _ => return None,
        })
    }
    pub fn arity(self) -> usize {
        match self {
            Func::Min | Func::Max => 2,
            _ => 1,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Func::Sin => "sin",
            Func::Cos => "cos",
            Func::Tan => "tan",
            Func::Exp => "exp",
            Func::Log => "log",
            Func::Sqrt => "sqrt",
            Func::Tanh => "tanh",
            Func::Abs => "abs",
            Func::Min => "min",
            Func::Max => "max",
        }
    }
}

/// A parse error at a 1-based column of the source.
#[derive(Clone, Debug, PartialEq)]
pub struct ParseError {
    pub column: usize,
    pub message: String,
}

impl ParseError {
    /// The source line with a caret under the error column.
    pub fn caret(&self, src: &str) -> String {
        format!(
            "  {}\n  {}^",
            src,
            " ".repeat(self.column.saturating_sub(1))
        )
    }
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "column {}: {}", self.column, self.message)
    }
}

#[derive(Clone, Debug, PartialEq)]
enum Tok {
    Num(f64),
    Ident(String),
    Op(char),
    LParen,
    RParen,
    Comma,
    End,
}

struct Lexer {
    toks: Vec<(Tok, usize)>,
}

fn lex(src: &str) -> Result<Lexer, ParseError> {
    let chars: Vec<char> = src.chars().collect();
    let mut toks = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let col = i + 1;
        if c.is_whitespace() {
            i += 1;
        } else if c.is_ascii_digit()
            || (c == '.' && chars.get(i + 1).is_some_and(|d| d.is_ascii_digit()))
        {
            let start = i;
            while i < chars.len() && (chars[i].is_ascii_digit() || chars[i] == '.') {
                i += 1;
            }
            if i < chars.len() && (chars[i] == 'e' || chars[i] == 'E') {
                let mut j = i + 1;
                if j < chars.len() && (chars[j] == '+' || chars[j] == '-') {
                    j += 1;
                }
                if j < chars.len() && chars[j].is_ascii_digit() {
                    i = j;
                    while i < chars.len() && chars[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            let text: String = chars[start..i].iter().collect();
            let v: f64 = text.parse().map_err(|_| ParseError {
                column: col,
                message: format!("malformed number '{text}'"),
            })?;
            if !v.is_finite() {
                return Err(ParseError {
                    column: col,
                    message: format!("number '{text}' is not finite"),
                });
            }
            toks.push((Tok::Num(v), col));
        } else if c.is_alphabetic() || c == '_' {
            let start = i;
            while i < chars.len() && (chars[i].is_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
            toks.push((Tok::Ident(chars[start..i].iter().collect()), col));
        } else {
            let t = match c {
                '+' | '-' | '*' | '/' | '^' => Tok::Op(c),
                '(' => Tok::LParen,
                ')' => Tok::RParen,
                ',' => Tok::Comma,
                _ => {
                    return Err(ParseError {
                        column: col,
                        message: format!("unexpected character '{c}'"),
                    })
                }
            };
            toks.push((t, col));
            i += 1;
        }
    }
    toks.push((Tok::End, chars.len() + 1));
    Ok(Lexer { toks })
}

struct Parser<'a> {
    toks: Vec<(Tok, usize)>,
    pos: usize,
    vars: &'a [String],
    params: &'a BTreeMap<String, f64>,
}

impl Parser<'_> {
    fn peek(&self) -> &Tok {
        &self.toks[self.pos].0
    }
    fn col(&self) -> usize {
        self.toks[self.pos].1
    }
    fn next(&mut self) -> (Tok, usize) {
        let t = self.toks[self.pos].clone();
        if self.pos + 1 < self.toks.len() {
            self.pos += 1;
        }
        t
    }
    fn err<T>(&self, col: usize, msg: impl Into<String>) -> Result<T, ParseError> {
        Err(ParseError {
            column: col,
            message: msg.into(),
        })
    }

    // expr := term (('+'|'-') term)*
    fn expr(&mut self) -> Result<Expr, ParseError> {
        let mut lhs = self.term()?;
        while let Tok::Op(c @ ('+' | '-')) = *self.peek() {
            self.next();
            let rhs = self.term()?;
            let op = if c == '+' { BinOp::Add } else { BinOp::Sub };
            lhs = Expr::Bin(op, Box::new(lhs), Box::new(rhs));
        }
        Ok(lhs)
    }

    // term := unary (('*'|'/') unary)*
    fn term(&mut self) -> Result<Expr, ParseError> {
        let mut lhs = self.unary()?;
        while let Tok::Op(c @ ('*' | '/')) = *self.peek() {
            let col = self.col();
            self.next();
            let rhs = self.unary()?;
            if c == '/' {
                if let Expr::Num(v) = rhs {
                    if v == 0.0 {
                        return self.err(col, "division by the literal zero");
                    }
                }
            }
            let op = if c == '*' { BinOp::Mul } else { BinOp::Div };
            lhs = Expr::Bin(op, Box::new(lhs), Box::new(rhs));
        }
        Ok(lhs)
    }

    // unary := '-' unary | '+' unary | power
    fn unary(&mut self) -> Result<Expr, ParseError> {
        match *self.peek() {
            Tok::Op('-') => {
                self.next();
                let e = self.unary()?;
                Ok(match e {
                    Expr::Num(v) => Expr::Num(-v),
                    e => Expr::Neg(Box::new(e)),
                })
            }
            Tok::Op('+') => {
                self.next();
                self.unary()
            }
            _ => self.power(),
        }
    }

    // power := atom ('^' unary)?   (right-associative; -x^2 = -(x^2))
    fn power(&mut self) -> Result<Expr, ParseError> {
        let base = self.atom()?;
        if let Tok::Op('^') = *self.peek() {
            let col = self.col();
            self.next();
            let exp_col = self.col();
            let exp = self.unary()?;
            return match exp {
                Expr::Num(v) if v == v.trunc() && v.abs() <= 1024.0 => {
                    Ok(Expr::PowI(Box::new(base), v as i32))
                }
                Expr::Num(v) if !v.is_finite() => self.err(exp_col, "non-finite exponent"),
                e => {
                    let _ = col;
                    Ok(Expr::Pow(Box::new(base), Box::new(e)))
                }
            };
        }
        Ok(base)
    }

    fn atom(&mut self) -> Result<Expr, ParseError> {
        let (tok, col) = self.next();
        match tok {
            Tok::Num(v) => Ok(Expr::Num(v)),
            Tok::LParen => {
                let e = self.expr()?;
                match self.next() {
                    (Tok::RParen, _) => Ok(e),
                    (_, c) => self.err(c, "expected ')'"),
                }
            }
            Tok::Ident(name) => {
                if let Tok::LParen = *self.peek() {
                    let Some(func) = Func::from_name(&name) else {
                        return self.err(col, format!("unknown function '{name}'"));
                    };
                    self.next();
                    let mut args = Vec::new();
                    if *self.peek() != Tok::RParen {
                        loop {
                            args.push(self.expr()?);
                            match self.peek() {
                                Tok::Comma => {
                                    self.next();
                                }
                                _ => break,
                            }
                        }
                    }
                    match self.next() {
                        (Tok::RParen, _) => {}
                        (_, c) => return self.err(c, "expected ')' or ','"),
                    }
                    if args.len() != func.arity() {
                        return self.err(
                            col,
                            format!(
                                "{} takes {} argument(s), got {}",
                                func.name(),
                                func.arity(),
                                args.len()
                            ),
                        );
                    }
                    return Ok(Expr::Call(func, args));
                }
                if let Some(i) = self.vars.iter().position(|v| *v == name) {
                    return Ok(Expr::Var(i));
                }
                if let Some(v) = self.params.get(&name) {
                    if !v.is_finite() {
                        return self.err(col, format!("parameter '{name}' is not finite"));
                    }
                    return Ok(Expr::Num(*v));
                }
                match name.as_str() {
                    "pi" => Ok(Expr::Num(std::f64::consts::PI)),
                    _ if Func::from_name(&name).is_some() => {
                        self.err(col, format!("function '{name}' needs parentheses"))
                    }
                    _ => self.err(col, format!("unknown name '{name}'")),
                }
            }
            Tok::End => self.err(col, "unexpected end of expression"),
            Tok::RParen => self.err(col, "unexpected ')'"),
            Tok::Comma => self.err(col, "unexpected ','"),
            Tok::Op(c) => self.err(col, format!("unexpected operator '{c}'")),
        }
    }
}

/// Parse `src` with variables `vars` (index order = `Var` index) and constant parameters.
pub fn parse(
    src: &str,
    vars: &[String],
    params: &BTreeMap<String, f64>,
) -> Result<Expr, ParseError> {
    let lexer = lex(src)?;
    let mut p = Parser {
        toks: lexer.toks,
        pos: 0,
        vars,
        params,
    };
    let e = p.expr()?;
    match p.peek() {
        Tok::End => Ok(e),
        _ => p.err(p.col(), "unexpected text after the expression"),
    }
}

/// Whether variable `v` occurs in `e` (used to decide when an interval hull is exact).
pub fn occurrences(e: &Expr, v: usize) -> usize {
    match e {
        Expr::Num(_) => 0,
        Expr::Var(i) => usize::from(*i == v),
        Expr::Neg(a) | Expr::PowI(a, _) => occurrences(a, v),
        Expr::Bin(_, a, b) | Expr::Pow(a, b) => occurrences(a, v) + occurrences(b, v),
        Expr::Call(_, args) => args.iter().map(|a| occurrences(a, v)).sum(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vars() -> Vec<String> {
        vec!["x1".into(), "x2".into(), "u".into()]
    }

    #[test]
    fn precedence_and_unary_minus() {
        let p = BTreeMap::new();
        let e = parse("-x1^2", &vars(), &p).unwrap();
        assert_eq!(
            e,
            Expr::Neg(Box::new(Expr::PowI(Box::new(Expr::Var(0)), 2)))
        );
        let e = parse("x1 + 2*x2", &vars(), &p).unwrap();
        assert!(matches!(e, Expr::Bin(BinOp::Add, _, _)));
        let e = parse("x1^0.5", &vars(), &p).unwrap();
        assert!(matches!(e, Expr::Pow(_, _)));
        let e = parse("1e-3*u", &vars(), &p).unwrap();
        assert_eq!(
            e,
            Expr::Bin(
                BinOp::Mul,
                Box::new(Expr::Num(1e-3)),
                Box::new(Expr::Var(2))
            )
        );
    }

    #[test]
    fn errors_have_columns() {
        let p = BTreeMap::new();
        let e = parse("x1 + y", &vars(), &p).unwrap_err();
        assert_eq!(e.column, 6);
        assert!(e.message.contains("unknown name 'y'"));
        let e = parse("x1 / 0", &vars(), &p).unwrap_err();
        assert_eq!(e.column, 4);
        let e = parse("max(x1)", &vars(), &p).unwrap_err();
        assert!(e.message.contains("takes 2"));
        let e = parse("(x1 + x2", &vars(), &p).unwrap_err();
        assert!(e.message.contains("expected ')'"));
        let e = parse("1e999", &vars(), &p).unwrap_err();
        assert!(e.message.contains("not finite"));
        assert!(parse("x1 $ 2", &vars(), &p)
            .unwrap_err()
            .caret("x1 $ 2")
            .ends_with("   ^"));
    }

    #[test]
    fn params_are_substituted() {
        let mut p = BTreeMap::new();
        p.insert("dt".to_string(), 0.1);
        let e = parse("dt*x1", &vars(), &p).unwrap();
        assert_eq!(
            e,
            Expr::Bin(BinOp::Mul, Box::new(Expr::Num(0.1)), Box::new(Expr::Var(0)))
        );
    }
}
