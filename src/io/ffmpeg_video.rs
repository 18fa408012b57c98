//! Any video FFmpeg reads (HEVC, VP9, AV1, MJPEG, … in MP4, MKV, AVI, …), behind the `ffmpeg`
//! cargo feature (links the system's libavformat/libavcodec/libswscale). Frames come out as
//! grey images in display order with stamps from the stream's presentation times.

use std::path::Path;

use ffmpeg_next as ffmpeg;

use super::video::{VideoError, VideoFrame};
use crate::core::frame::GrayImage;

fn error(path: &Path, why: impl std::fmt::Display) -> VideoError {
    VideoError::Container { path: path.to_path_buf(), why: why.to_string() }
}

/// Decodes the best video stream of `path`, calling `sink` for every frame (and every packet
/// that fails, by index). Returns the stream's nominal frame rate, Hz.
pub fn decode_with_ffmpeg(path: &Path, mut sink: impl FnMut(VideoFrame)) -> Result<f64, VideoError> {
    ffmpeg::init().map_err(|e| error(path, e))?;
    let mut input = ffmpeg::format::input(path).map_err(|e| error(path, e))?;
    let stream = input
        .streams()
        .best(ffmpeg::media::Type::Video)
        .ok_or_else(|| VideoError::NoH264 { path: path.to_path_buf(), tracks: "no video stream".into() })?;
    let index = stream.index();
    let time_base = f64::from(stream.time_base());
    let rate = f64::from(stream.avg_frame_rate());
    let context = ffmpeg::codec::context::Context::from_parameters(stream.parameters()).map_err(|e| error(path, e))?;
    let mut decoder = context.decoder().video().map_err(|e| error(path, e))?;
    let mut scaler: Option<(ffmpeg::format::Pixel, u32, u32, ffmpeg::software::scaling::Context)> = None;
    let mut first_pts: Option<i64> = None;
    let mut packet_index = 0usize;
    let mut receive = |decoder: &mut ffmpeg::decoder::Video, sink: &mut dyn FnMut(VideoFrame)| {
        let mut frame = ffmpeg::frame::Video::empty();
        while decoder.receive_frame(&mut frame).is_ok() {
            let (format, w, h) = (frame.format(), frame.width(), frame.height());
            if scaler.as_ref().is_none_or(|(f, sw, sh, _)| (*f, *sw, *sh) != (format, w, h)) {
                match ffmpeg::software::scaling::Context::get(
                    format,
                    w,
                    h,
                    ffmpeg::format::Pixel::GRAY8,
                    w,
                    h,
                    ffmpeg::software::scaling::Flags::BILINEAR,
                ) {
                    Ok(s) => scaler = Some((format, w, h, s)),
                    Err(e) => {
                        sink(VideoFrame::Unreadable(format!("a {w}x{h} {format:?} frame: {e}")));
                        continue;
                    }
                }
            }
            let mut grey = ffmpeg::frame::Video::empty();
            let Some((_, _, _, s)) = scaler.as_mut() else { continue };
            if let Err(e) = s.run(&frame, &mut grey) {
                sink(VideoFrame::Unreadable(format!("converting a frame to grey: {e}")));
                continue;
            }
            let stride = grey.stride(0);
            let data = grey.data(0);
            let pixels: Vec<u8> =
                (0..h as usize).flat_map(|y| data[y * stride..y * stride + w as usize].iter().copied()).collect();
            let pts = frame.timestamp().or(frame.pts()).unwrap_or(0);
            let first = *first_pts.get_or_insert(pts);
            match GrayImage::new(w, h, pixels) {
                Some(image) => sink(VideoFrame::Picture { stamp_s: (pts - first) as f64 * time_base, image }),
                None => sink(VideoFrame::Unreadable(format!("an empty {w}x{h} frame"))),
            }
        }
    };
    for (stream, packet) in input.packets() {
        if stream.index() != index {
            continue;
        }
        if let Err(e) = decoder.send_packet(&packet) {
            sink(VideoFrame::Unreadable(format!("packet {packet_index}: {e}")));
        }
        packet_index += 1;
        receive(&mut decoder, &mut sink);
    }
    let _ = decoder.send_eof();
    receive(&mut decoder, &mut sink);
    Ok(rate)
}
