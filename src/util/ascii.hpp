#pragma once
// ASCII case folding for file extensions, CSV headers and format keywords: independent of the
// C locale (std::tolower is not), and only A-Z change.
#include <string>
#include <string_view>

namespace scanforge::util {

inline std::string ascii_lower(std::string_view s) {
  std::string out(s);
  for (char& c : out)
    if (c >= 'A' && c <= 'Z') c = char(c - 'A' + 'a');
  return out;
}

}  // namespace scanforge::util
