// Sort-last compositing: ordered premultiplied sub-buffers, front to back.
#pragma once
#include "shared.h"

namespace lfdvr {

// One brick's segment into its sub-buffer pixel, or one sub-buffer into the
// final pixel: dst is in front, src behind.
LFDVR_HD void composite_under(Rgba& dst, const float* src) {
    float t = 1.0f - dst.a;
    dst.r += t * src[0];
    dst.g += t * src[1];
    dst.b += t * src[2];
    dst.a += t * src[3];
}

// Rectangle of pixels [x0, x1) x [y0, y1) of one view.
struct PixelRect {
    int x0, y0, x1, y1;
};

// A sub-buffer of a view: its rectangle and where its pixels start in the pool.
struct SubBuffer {
    PixelRect rect;
    i64 offset;  // in floats
};

// Composite the ordered sub-buffers of one view over the tile `tile`, writing
// the view image (row-major RGBA float, `width` pixels per row).
LFDVR_HD void composite_tile(const SubBuffer* buffers, int count, const float* pool, PixelRect tile, int width,
                             float* image) {
    for (int y = tile.y0; y < tile.y1; ++y) {
        for (int x = tile.x0; x < tile.x1; ++x) {
            Rgba acc = {0.0f, 0.0f, 0.0f, 0.0f};
            for (int s = 0; s < count; ++s) {
                PixelRect r = buffers[s].rect;
                if (x < r.x0 || x >= r.x1 || y < r.y0 || y >= r.y1) continue;
                const float* p = pool + buffers[s].offset + 4 * ((i64)(y - r.y0) * (r.x1 - r.x0) + (x - r.x0));
                composite_under(acc, p);
            }
            float* o = image + 4 * ((i64)y * width + x);
            o[0] = acc.r;
            o[1] = acc.g;
            o[2] = acc.b;
            o[3] = acc.a;
        }
    }
}

}  // namespace lfdvr
