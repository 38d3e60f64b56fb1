// The big buffers of a render (its brick pool, its sub-buffers, the light
// field it returns, the brick pass's entries), each kept for the next
// render in a slot of its own: a stream renders the same rig every step,
// and reusing mapped pages costs a memset (or nothing) where fresh ones cost
// page faults, taken by the render threads inside the render's own time. A
// render that needs much less memory, or runs while another holds the slot,
// maps its own.
#pragma once
#include <algorithm>
#include <cstring>
#include <mutex>

#include "big_buffer.h"
#include "device.h"

namespace lfdvr {

enum class BufferUse { pool, subbuffers, image, entries };

template <typename T>
class BufferCache {
public:
    // n elements, zeroed where `zeroed` (else their contents are undefined).
    BigBuffer<T> take(i64 count, bool zeroed) {
        std::unique_lock<std::mutex> lock(mutex_, std::try_to_lock);
        const size_t n = (size_t)std::max<i64>(count, 1);
        if (lock.owns_lock() && cached_n_ >= n && n >= cached_n_ / 4) {
            BigBuffer<T> b = std::move(cached_);
            cached_n_ = 0;
            lock.unlock();
            if (zeroed) zero(b.get(), n);
            return b;
        }
        if (lock.owns_lock()) {  // a kept buffer that does not fit is given back first
            BigBuffer<T> unfit = std::move(cached_);
            cached_n_ = 0;
        }
        return BigBuffer<T>(n);  // fresh pages are zero
    }
    void give(BigBuffer<T> b, i64 count) {
        std::lock_guard<std::mutex> lock(mutex_);
        cached_ = std::move(b);
        cached_n_ = (size_t)std::max<i64>(count, 1);
    }

    // The process-wide cache of one element type and use. Never destroyed:
    // a light field numpy frees during interpreter shutdown still gives its
    // pages back to a live cache (the OS takes them all at exit).
    static BufferCache& shared(BufferUse use) {
        static BufferCache* cache = new BufferCache[4];
        return cache[(int)use];
    }

private:
    static void zero(T* p, size_t n) {
        const i64 chunk = 1 << 20;
#pragma omp parallel for schedule(static)
        for (i64 c = 0; c < (i64)((n + chunk - 1) / chunk); ++c)
            std::memset(p + c * chunk, 0, sizeof(T) * std::min<size_t>(chunk, n - c * chunk));
    }
    std::mutex mutex_;
    BigBuffer<T> cached_;
    size_t cached_n_ = 0;
};

}  // namespace lfdvr
