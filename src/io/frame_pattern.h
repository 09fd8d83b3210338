#pragma once
#include <string>

namespace dr {

// An output path with a frame field: a run of '#' (its length is the zero-padded width, so
// "####" gives 0007) or a printf-style "%d" / "%04d".
class FramePattern {
  public:
    explicit FramePattern(const std::string& pattern);  // throws InputError on a bad % field
    bool has_frame_field() const { return width_ >= 0; }
    std::string path(int frame) const;
    const std::string& spelling() const { return spelling_; }
    // The pattern as printf and ffmpeg's image2 demuxer read it: the frame field as %0Nd and
    // every literal '%' doubled. Only for a pattern with a frame field.
    std::string printf_spelling() const;

  private:
    std::string spelling_, prefix_, suffix_;
    int width_ = -1;
};

}  // namespace dr
