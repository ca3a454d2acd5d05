// Whole files as strings, byte for byte (binary mode: a test's damaged file keeps its NULs).
#pragma once

#include <filesystem>
#include <string>

namespace magcal::testing {

// The file's bytes; "" when it cannot be read.
std::string read_text(const std::filesystem::path& path);
// Replaces the file's contents with `text`.
void write_text(const std::filesystem::path& path, const std::string& text);
// Replaces the file's contents with `text` gzip-compressed (what `magcal fit FILE.gz` reads).
void write_gzip(const std::filesystem::path& path, const std::string& text);
// Whether `text` is well-formed UTF-8 (RFC 3629: no overlong forms, no surrogates, at most
// U+10FFFF), as Python's bytes.decode() and a parameter editor read it.
bool is_utf8(const std::string& text);

}  // namespace magcal::testing
