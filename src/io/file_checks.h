#pragma once
#include <filesystem>
#include <string>
#include <vector>

namespace dr {

// The whitespace-separated words of a line of text, as `>>` reads them.
std::vector<std::string> words_of(const std::string& line);
// `text` with every byte outside printable ASCII as \xNN: a token quoted from a binary or
// corrupt file must not put control bytes (or a NUL) into a one-line error message.
std::string printable(const std::string& text);
// An error line as a terminal should show it: control characters (C0, DEL and C1) and bytes that
// are not UTF-8 as \xNN, so that no name typed or loaded can move the cursor, clear the screen or
// end the line; valid UTF-8 (a path with accents) stays as it is. Text from printable() is left
// unchanged, so messages that escaped their tokens already are not escaped twice.
std::string terminal_safe(const std::string& text);

// The path's extension in lower case, with its dot ("" when it has none).
std::string lower_extension(const std::string& path);

// What the file system says about a path. std::filesystem's throwing calls would escape as a
// filesystem_error on a path the OS cannot even look up (a name too long, no permission), so
// every user-given path is looked up through here.
struct PathLookup {
    std::filesystem::file_status status;
    std::string problem;  // the OS's reason it could not look, e.g. "File name too long"; or ""
    bool exists() const { return std::filesystem::exists(status); }
};
PathLookup look_up(const std::string& path);

// Whether the path names anything; throws InputError naming the path when the OS cannot tell.
bool path_exists(const std::string& path);

// Creates the directory and its parents; throws InputError naming it when that fails.
void create_output_dir(const std::filesystem::path& dir);

// Throws InputError naming the path unless it is an existing, readable, non-empty regular file
// (a device or a pipe could be read forever);
// `kind` completes "is a directory, not a <kind>".
void check_readable_file(const std::string& path, const std::string& kind);

}  // namespace dr
