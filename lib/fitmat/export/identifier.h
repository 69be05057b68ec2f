// Names from input (a sample's free-text name) mapped onto what generated code and file
// names allow. Never pasted: every character outside the allowed set is replaced.
#pragma once

#include <string>

namespace fitmat {

// An MDL identifier [A-Za-z_][A-Za-z0-9_]*, not an MDL keyword, never empty: other
// characters become '_', a leading digit gets a prefix, keywords get a suffix.
std::string mdl_identifier(const std::string &name);
// A string literal body for an MDL annotation: printable ASCII kept, '"' and '\\'
// escaped, everything else (newlines, control and non-ASCII bytes) replaced by '?'.
std::string mdl_string(const std::string &text);
// A file name stem: [A-Za-z0-9_-], no '..', never empty.
std::string file_stem(const std::string &name);

} // namespace fitmat
