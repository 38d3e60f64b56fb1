// Large allocations straight from the kernel, zeroed, with transparent huge
// pages advised. A bricked render of a wide rig holds ~1 GB of sub-buffers;
// on 4 KiB pages their first-touch faults cost seconds of kernel time and
// serialise the render threads on the address-space lock.
#pragma once
#include <sys/mman.h>

#include <cstddef>
#include <new>
#include <utility>

namespace lfdvr {

template <typename T>
class BigBuffer {
public:
    BigBuffer() = default;
    explicit BigBuffer(size_t n) : bytes_(sizeof(T) * (n ? n : 1)) {
        void* p = mmap(nullptr, bytes_, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
        if (p == MAP_FAILED) throw std::bad_alloc();
#ifdef MADV_HUGEPAGE
        if (bytes_ >= (size_t(4) << 20)) madvise(p, bytes_, MADV_HUGEPAGE);
#endif
        data_ = static_cast<T*>(p);
    }
    // Takes ownership of a mapping that release() gave up.
    static BigBuffer adopt(std::pair<T*, size_t> region) {
        BigBuffer b;
        b.data_ = region.first, b.bytes_ = region.second;
        return b;
    }
    BigBuffer(BigBuffer&& o) noexcept { *this = std::move(o); }
    BigBuffer& operator=(BigBuffer&& o) noexcept {
        std::swap(data_, o.data_);
        std::swap(bytes_, o.bytes_);
        return *this;
    }
    BigBuffer(const BigBuffer&) = delete;
    BigBuffer& operator=(const BigBuffer&) = delete;
    ~BigBuffer() {
        if (data_) munmap(data_, bytes_);
    }
    T* get() const { return data_; }
    T& operator[](size_t i) const { return data_[i]; }
    // Gives up ownership: the caller munmaps (data, bytes) itself.
    std::pair<T*, size_t> release() {
        std::pair<T*, size_t> r{data_, bytes_};
        data_ = nullptr, bytes_ = 0;
        return r;
    }

private:
    T* data_ = nullptr;
    size_t bytes_ = 0;
};

}  // namespace lfdvr
