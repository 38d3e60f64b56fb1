// Sort-last compositing of ordered premultiplied sub-buffers, front to back:
// the WGSL twin of composite.h (composite_under, composite_tile for one pixel).

fn composite_pixel(b0: u32, b1: u32, x: i32, y: i32) -> vec4<f32> {
    var dst = vec4<f32>(0.0);
    for (var s = b0; s < b1; s = s + 1u) {
        let sb = buffers[s];
        if (x < sb.x0 || x >= sb.x1 || y < sb.y0 || y >= sb.y1) { continue; }
        let p = sb.offset + 4u * (u32(y - sb.y0) * u32(sb.x1 - sb.x0) + u32(x - sb.x0));
        let t = 1.0 - dst.a;
        dst = vec4<f32>(dst.r + t * subbuf[p], dst.g + t * subbuf[p + 1u], dst.b + t * subbuf[p + 2u],
                        dst.a + t * subbuf[p + 3u]);
    }
    return dst;
}
